//! Branch-free f32 arithmetic for the sampling planners' inner loops: a counter-based random
//! generator, `ln`, `exp`, and Box–Muller normals, written with plain arithmetic and bit
//! operations only, so that loops over lanes of them vectorise on any target (SSE2, AVX2,
//! NEON) and give bit-identical results on all of them (no fused multiply–add, no libm).
//!
//! Accuracy (checked against f64 in the tests): `ln` and `exp` within 2 ulp-ish relative
//! error (< 3e-7) over the ranges the planners use; the normals' empirical distribution
//! matches Φ to the sampling error of 10⁶ draws. Tails are truncated at 5.77σ (u₁ ≥ 2⁻²⁴),
//! a probability of 8e-9 per draw.

/// murmur3's 32-bit finaliser: a bijective mixer with full avalanche.
#[inline(always)]
pub fn fmix32(mut h: u32) -> u32 {
    h ^= h >> 16;
    h = h.wrapping_mul(0x85eb_ca6b);
    h ^= h >> 13;
    h = h.wrapping_mul(0xc2b2_ae35);
    h ^ (h >> 16)
}

/// A counter-based stream: the random word at counter `ctr` of the stream with key
/// `(a, b)`. Two rounds of [`fmix32`] with both key words, so streams whose keys differ in
/// either word are unrelated (no shifted copies, unlike a Weyl sequence per key).
#[inline(always)]
pub fn counter_word(a: u32, b: u32, ctr: u32) -> u32 {
    fmix32(fmix32(ctr ^ a).wrapping_add(b))
}

/// The key of stream `k` under a 64-bit `seed`.
pub fn stream_key(seed: u64, k: u64) -> (u32, u32) {
    let s0 = seed as u32;
    let s1 = (seed >> 32) as u32;
    let k0 = k as u32;
    let k1 = (k >> 32) as u32;
    let a = fmix32(fmix32(k0 ^ s0).wrapping_add(k1 ^ 0x9e37_79b9));
    let b = fmix32(fmix32(k0.wrapping_add(s1) ^ 0x7f4a_7c15).wrapping_add(k1));
    (a, b)
}

/// Natural logarithm of a positive, normal f32 (Cephes `logf`: mantissa in [√½, √2), a
/// degree-9 polynomial, the exponent added in two parts).
#[inline(always)]
pub fn ln(x: f32) -> f32 {
    let bits = x.to_bits();
    // x = m · 2^e with m in [0.5, 1).
    let e = ((bits >> 23) & 0xff) as i32 - 126;
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f00_0000);
    let small = m < std::f32::consts::FRAC_1_SQRT_2;
    let e = (e - small as i32) as f32;
    let m = if small { m + m - 1.0 } else { m - 1.0 };
    let z = m * m;
    let mut y = 7.037_683_6e-2f32;
    y = y * m - 1.151_461e-1;
    y = y * m + 1.167_699_9e-1;
    y = y * m - 1.242_014_1e-1;
    y = y * m + 1.424_932_3e-1;
    y = y * m - 1.666_805_8e-1;
    y = y * m + 2.000_071_5e-1;
    y = y * m - 2.499_999_4e-1;
    y = y * m + 3.333_333e-1;
    y = y * m * z;
    y += -2.121_944_4e-4 * e;
    y += -0.5 * z;
    m + y + 0.693_359_4 * e
}

/// e^x for x in [−87, 88] (clamped outside): rounding by the 1.5·2²³ trick (no `floor`,
/// which is a libm call on baseline x86-64), Cody–Waite reduction, Cephes' degree-5
/// polynomial, and the power of two built from bits.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0; // 1.5 · 2²³
    let x = if x < -87.0 { -87.0 } else { x };
    let x = if x > 88.0 { 88.0 } else { x };
    let t = x * std::f32::consts::LOG2_E + MAGIC;
    // The integer n = round(x·log₂e) sits in the low mantissa bits of t.
    let n = (t.to_bits() as i32).wrapping_sub(MAGIC.to_bits() as i32);
    let nf = t - MAGIC;
    let r = x - nf * 0.693_359_4 - nf * -2.121_944_4e-4;
    let mut p = 1.987_569_1e-4f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let y = p * r * r + r + 1.0;
    y * f32::from_bits(((n + 127) as u32) << 23)
}

/// Two independent standard normals from two random words (Box–Muller): the radius from the
/// first word's top 24 bits (u₁ in (0, 1]), the angle from the second's (its top two bits
/// pick the quadrant, the next 22 a uniform offset within it).
#[inline(always)]
pub fn normal_pair(w1: u32, w2: u32) -> (f32, f32) {
    const TWO_M24: f32 = 1.0 / 16_777_216.0;
    // Through i32: the values fit, and u32 → f32 has no vector instruction before AVX-512.
    let u1 = ((w1 >> 8) + 1) as i32 as f32 * TWO_M24;
    let r = (-2.0 * ln(u1)).sqrt();
    let q = w2 >> 30;
    // φ uniform in (−π/4, π/4): cell centres of a 2²² grid.
    let frac = ((w2 >> 8) & 0x3f_ffff) as i32 as f32 + 0.5;
    let phi = frac * (std::f32::consts::FRAC_PI_2 / 4_194_304.0) - std::f32::consts::FRAC_PI_4;
    let z = phi * phi;
    let s = ((-1.951_529_6e-4 * z + 8.332_161e-3) * z - 1.666_665_5e-1) * z * phi + phi;
    let c = ((2.443_315_7e-5 * z - 1.388_731_6e-3) * z + 4.166_664_6e-2) * z * z - 0.5 * z + 1.0;
    // θ = φ + q·π/2: rotate (cos φ, sin φ) by quarter turns.
    let (odd, neg) = (q & 1 == 1, q >= 2);
    let (cq, sq) = if odd { (-s, c) } else { (c, s) };
    let (cq, sq) = if neg { (-cq, -sq) } else { (cq, sq) };
    (r * cq, r * sq)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_matches_f64_across_the_unit_interval_and_beyond() {
        let mut worst = 0.0f64;
        // Every 2⁻²⁴ step of (0, 1] at a stride, plus values above 1.
        let mut i = 1u32;
        while i <= 1 << 24 {
            let x = i as f32 / 16_777_216.0;
            let got = ln(x) as f64;
            let want = (x as f64).ln();
            let err = (got - want).abs() / want.abs().max(1e-3);
            worst = worst.max(err);
            i += 97;
        }
        for x in [1.5f32, 2.0, 10.0, 1e6, 3.0e38] {
            let err = (ln(x) as f64 - (x as f64).ln()).abs() / (x as f64).ln();
            worst = worst.max(err);
        }
        assert!(worst < 3e-7, "worst relative error {worst}");
    }

    #[test]
    fn exp_matches_f64() {
        let mut worst = 0.0f64;
        let mut x = -80.0f32;
        while x < 80.0 {
            let err = (exp(x) as f64 - (x as f64).exp()).abs() / (x as f64).exp();
            worst = worst.max(err);
            x += 0.001_37;
        }
        assert!(worst < 3e-7, "worst relative error {worst}");
        assert!(exp(-1000.0) > 0.0 && exp(1000.0).is_finite());
    }

    /// Standard normal CDF: Simpson's rule on the density from −8 to x (error far below
    /// the 1e-3 the comparison needs).
    fn phi(x: f64) -> f64 {
        let (a, n) = (-8.0, 4000);
        let h = (x - a) / n as f64;
        let f = |t: f64| (-0.5 * t * t).exp() / (2.0 * std::f64::consts::PI).sqrt();
        let mut s = f(a) + f(x);
        for i in 1..n {
            s += f(a + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        s * h / 3.0
    }

    #[test]
    fn normals_have_the_standard_distribution_and_are_uncorrelated() {
        let (a, b) = stream_key(7, 3);
        let n = 500_000u32;
        let mut xs = Vec::with_capacity(2 * n as usize);
        let (mut s1, mut s2, mut s12) = (0.0f64, 0.0f64, 0.0f64);
        for i in 0..n {
            let (z0, z1) = normal_pair(counter_word(a, b, 2 * i), counter_word(a, b, 2 * i + 1));
            let (z0, z1) = (z0 as f64, z1 as f64);
            s1 += z0 + z1;
            s2 += z0 * z0 + z1 * z1;
            s12 += z0 * z1;
            xs.push(z0);
            xs.push(z1);
        }
        let m = xs.len() as f64;
        assert!((s1 / m).abs() < 5e-3, "mean {}", s1 / m);
        assert!((s2 / m - 1.0).abs() < 8e-3, "variance {}", s2 / m);
        assert!(
            (s12 / n as f64).abs() < 8e-3,
            "pair correlation {}",
            s12 / n as f64
        );
        xs.sort_by(|p, q| p.total_cmp(q));
        // Kolmogorov–Smirnov distance at a grid of points: 1.63/√m is the 1 % critical value.
        let crit = 1.63 / m.sqrt();
        for x in [-3.0, -2.0, -1.0, -0.5, 0.0, 0.3, 1.0, 2.0, 3.0] {
            let emp = xs.partition_point(|&v| v < x) as f64 / m;
            assert!(
                (emp - phi(x)).abs() < crit,
                "F({x}) = {emp}, Φ = {}",
                phi(x)
            );
        }
    }

    #[test]
    fn streams_of_different_keys_are_uncorrelated() {
        let (a0, b0) = stream_key(1, 0);
        let (a1, b1) = stream_key(1, 1);
        let (a2, b2) = stream_key(2, 0);
        assert_ne!((a0, b0), (a1, b1));
        let mut c01 = 0.0f64;
        let mut c02 = 0.0f64;
        let n = 100_000u32;
        for i in 0..n {
            let u = |a, b| counter_word(a, b, i) as f64 / u32::MAX as f64 - 0.5;
            c01 += u(a0, b0) * u(a1, b1);
            c02 += u(a0, b0) * u(a2, b2);
        }
        // Var(u) = 1/12: the correlation's sampling sd is 1/√n ≈ 0.003.
        assert!((12.0 * c01 / n as f64).abs() < 0.015);
        assert!((12.0 * c02 / n as f64).abs() < 0.015);
    }
}
