//! Savitzky–Golay smoothing: least-squares polynomial fits over a sliding window, with the
//! edges handled by the fit of the first and last full window (SciPy's `mode='interp'`).

/// A smoother for one window length and polynomial order.
#[derive(Debug, Clone)]
pub struct SavGol {
    window: usize,
    /// Hat matrix H = V(VᵀV)⁻¹Vᵀ of the window, row-major: row i gives the fitted value at
    /// position i from the window's samples.
    hat: Vec<f64>,
}

impl SavGol {
    /// A smoother; `window` must be odd and larger than `order`.
    pub fn new(window: usize, order: usize) -> Self {
        assert!(
            window % 2 == 1 && window > order,
            "Savitzky–Golay needs an odd window longer than the order"
        );
        let m = order + 1;
        let half = (window / 2) as f64;
        // Vandermonde matrix of the centred positions, scaled to [−1, 1] for conditioning.
        let v: Vec<f64> = (0..window)
            .flat_map(|i| (0..m).map(move |p| ((i as f64 - half) / half.max(1.0)).powi(p as i32)))
            .collect();
        let mut vtv = vec![0.0; m * m];
        for a in 0..m {
            for b in 0..m {
                vtv[a * m + b] = (0..window).map(|i| v[i * m + a] * v[i * m + b]).sum();
            }
        }
        let inv = invert(&vtv, m);
        let mut hat = vec![0.0; window * window];
        for i in 0..window {
            for j in 0..window {
                let mut s = 0.0;
                for a in 0..m {
                    for b in 0..m {
                        s += v[i * m + a] * inv[a * m + b] * v[j * m + b];
                    }
                }
                hat[i * window + j] = s;
            }
        }
        SavGol { window, hat }
    }

    /// Smooths `x` into `out` (same length). Sequences shorter than the
    /// window are copied unchanged.
    pub fn apply(&self, x: &[f64], out: &mut [f64]) {
        let n = x.len();
        let w = self.window;
        if n < w {
            out.copy_from_slice(x);
            return;
        }
        let h = w / 2;
        let row = |r: usize, start: usize| -> f64 {
            (0..w).map(|j| self.hat[r * w + j] * x[start + j]).sum()
        };
        for (i, o) in out.iter_mut().enumerate() {
            *o = if i < h {
                row(i, 0)
            } else if i >= n - h {
                row(i - (n - w), n - w)
            } else {
                row(h, i - h)
            };
        }
    }
}

/// Gauss–Jordan inverse of a small, well-conditioned matrix.
fn invert(a: &[f64], m: usize) -> Vec<f64> {
    let mut aug = vec![0.0; m * 2 * m];
    for i in 0..m {
        for j in 0..m {
            aug[i * 2 * m + j] = a[i * m + j];
        }
        aug[i * 2 * m + m + i] = 1.0;
    }
    for c in 0..m {
        let p = (c..m)
            .max_by(|&x, &y| {
                aug[x * 2 * m + c]
                    .abs()
                    .total_cmp(&aug[y * 2 * m + c].abs())
            })
            .expect("rows");
        for j in 0..2 * m {
            aug.swap(c * 2 * m + j, p * 2 * m + j);
        }
        let d = aug[c * 2 * m + c];
        for j in 0..2 * m {
            aug[c * 2 * m + j] /= d;
        }
        for r in 0..m {
            if r != c {
                let f = aug[r * 2 * m + c];
                for j in 0..2 * m {
                    aug[r * 2 * m + j] -= f * aug[c * 2 * m + j];
                }
            }
        }
    }
    (0..m)
        .flat_map(|i| (0..m).map(move |j| (i, j)))
        .map(|(i, j)| aug[i * 2 * m + m + j])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn textbook_coefficients() {
        // The classic 5-point quadratic smoother: (−3, 12, 17, 12, −3)/35.
        let s = SavGol::new(5, 2);
        let want = [-3.0, 12.0, 17.0, 12.0, -3.0].map(|c| c / 35.0);
        for (j, w) in want.iter().enumerate() {
            assert!((s.hat[2 * 5 + j] - w).abs() < 1e-12);
        }
    }

    #[test]
    fn cubics_pass_through_unchanged_including_edges() {
        let s = SavGol::new(51, 3);
        let x: Vec<f64> = (0..300)
            .map(|i| {
                let t = i as f64 * 0.02;
                0.3 - 1.2 * t + 0.5 * t * t - 0.07 * t * t * t
            })
            .collect();
        let mut y = vec![0.0; 300];
        s.apply(&x, &mut y);
        for i in 0..300 {
            assert!((x[i] - y[i]).abs() < 1e-9, "sample {i}");
        }
    }
}
