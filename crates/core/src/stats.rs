//! Order statistics: the one definition of a median and a quantile that every figure of
//! dyna-lflh uses (benchmarks, import reports, latency figures, encounter statistics); and
//! the mean ± sample standard deviation of every figure reported over training seeds.
//!
//! A quantile is the nearest-rank value, no interpolation: of `n` sorted values the one at
//! rank `round((n − 1) · p)`. So the median of an even count is the upper of the two middle
//! values, and every reported figure is a value that was measured.

/// Sorts `v` in place by the IEEE total order (a NaN sorts after +∞), as every quantile here
/// expects its input.
pub fn sort(v: &mut [f64]) {
    v.sort_by(f64::total_cmp);
}

/// The `p`-quantile of `sorted` (ascending, as [`sort`] leaves it): the value at rank
/// `round((n − 1) · p)`, with `p` clamped to [0, 1]. `None` for no values or a NaN `p`.
pub fn quantile_sorted(sorted: &[f64], p: f64) -> Option<f64> {
    if sorted.is_empty() || p.is_nan() {
        return None;
    }
    let rank = ((sorted.len() - 1) as f64 * p.clamp(0.0, 1.0)).round() as usize;
    Some(sorted[rank])
}

/// The median of `v`, which is sorted in place: for an even count the upper of the two
/// middle values. `None` for no values.
pub fn median(v: &mut [f64]) -> Option<f64> {
    sort(v);
    quantile_sorted(v, 0.5)
}

/// The mean and the sample standard deviation (divisor n − 1) of `v`: what a figure over
/// training seeds reports as mean ± sd. The sd is 0 for one value; both are 0 for none.
pub fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    let sd = if v.len() > 1 {
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (m, sd)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// By hand: 1, 2, 6 have mean 3 and squared deviations 4 + 1 + 9 = 14 over n − 1 = 2.
    #[test]
    fn mean_sd_is_the_sample_figure() {
        let (m, sd) = mean_sd(&[1.0, 2.0, 6.0]);
        assert!((m - 3.0).abs() < 1e-15 && (sd - 7f64.sqrt()).abs() < 1e-15);
        assert_eq!(mean_sd(&[0.25]), (0.25, 0.0));
        assert_eq!(mean_sd(&[]), (0.0, 0.0));
    }
    use rand::RngExt;

    /// Independent truth: the value at rank k of a multiset is the one with at most k values
    /// strictly below it and more than k at or below it, found by counting, without sorting.
    fn by_counting(v: &[f64], k: usize) -> f64 {
        *v.iter()
            .find(|&&x| {
                let below = v.iter().filter(|&&y| y < x).count();
                let at_or_below = v.iter().filter(|&&y| y <= x).count();
                below <= k && at_or_below > k
            })
            .expect("some value has rank k")
    }

    #[test]
    fn quantiles_are_the_nearest_rank_values_found_by_counting() {
        let mut rng = crate::rng::rng_for(7, &[]);
        for n in 1..40 {
            // Few distinct values, so ties are common.
            let v: Vec<f64> = (0..n)
                .map(|_| rng.random_range(0..6) as f64 * 0.5 - 1.0)
                .collect();
            let mut sorted = v.clone();
            sort(&mut sorted);
            for &p in &[0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99, 1.0] {
                let k = ((n - 1) as f64 * p).round() as usize;
                assert_eq!(
                    quantile_sorted(&sorted, p),
                    Some(by_counting(&v, k)),
                    "n {n} p {p}"
                );
            }
            let mut m = v.clone();
            // The upper middle value: rank n / 2 for every n.
            assert_eq!(median(&mut m), Some(by_counting(&v, n / 2)), "n {n}");
        }
    }

    #[test]
    fn edges_are_refused_or_clamped() {
        assert_eq!(median(&mut []), None);
        assert_eq!(quantile_sorted(&[1.0, 2.0], f64::NAN), None);
        assert_eq!(quantile_sorted(&[1.0, 2.0, 3.0], -1.0), Some(1.0));
        assert_eq!(quantile_sorted(&[1.0, 2.0, 3.0], 7.0), Some(3.0));
        assert_eq!(median(&mut [4.0, 1.0]), Some(4.0));
        // A NaN sorts last, so it is the maximum, never the median of three.
        assert_eq!(median(&mut [f64::NAN, 2.0, 1.0]), Some(2.0));
    }
}
