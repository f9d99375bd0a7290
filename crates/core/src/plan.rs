//! Motion plans as LfLH sees them: body-frame windows cut from a recording, and the cubic
//! B-spline that the hallucination decoder fits to them.
//!
//! # Windows
//!
//! One window per recording sample i whose neighbourhood i − 8 … i + 112 (121 samples, 50 Hz)
//! lies in one contiguous segment. t = 0 is sample i, and everything is expressed in the robot's
//! body frame at t = 0: positions p' = R₀⁻¹(p − p₀), world velocities v' = R₀⁻¹v.
//!
//! - the **encoder input** is 4 × 121 (x, y, vx, vy), channel first;
//! - the 17 **reference points** are the positions at i + [`REFERENCE_OFFSETS`]: the recorded
//!   samples nearest to the times τ_j = (j − 1)·0.15 s at which each control point's basis
//!   function peaks; they pin the decoder's end points;
//! - the **label** is the 106 samples i … i + 105, t = 0 … 2.1 s.
//!
//! # The spline
//!
//! A uniform cubic B-spline with knots t_k = k·0.15 s, k = −3 … 17, and 17 control points
//! C_0 … C_16; it is valid on [t_0, t_14] = [0, 2.1] s, where every time has four active basis
//! functions. [`SplineBasis::label`] holds the basis and its first and second time
//! derivatives at the 106 label times as dense 106 × 17 matrices, so that the decoder's
//! positions, velocities and accelerations are B·C, B′·C and B″·C.

use crate::geom::{Pose2, Twist, Vec2};
use crate::recording::{DT, GRID_TOLERANCE, Recording};

/// Samples of a window before t = 0.
pub const WINDOW_BEFORE: usize = 8;
/// Samples of a window after t = 0.
pub const WINDOW_AFTER: usize = 112;
/// Samples in a window (i − 8 … i + 112).
pub const WINDOW_LEN: usize = WINDOW_BEFORE + 1 + WINDOW_AFTER;
/// Samples in the label (t = 0 … 2.1 s).
pub const LABEL_LEN: usize = 106;
/// Channels of the encoder input (x, y, vx, vy).
pub const ENCODER_CHANNELS: usize = 4;
/// Number of control points of the spline.
pub const NUM_CONTROL_POINTS: usize = 17;
/// Knot spacing of the spline (s).
pub const KNOT_DT: f64 = 0.15;
/// Index of the first knot: t_k = k·[`KNOT_DT`] for k = `KNOT_FIRST` … `KNOT_LAST`.
pub const KNOT_FIRST: i32 = -3;
/// Index of the last knot.
pub const KNOT_LAST: i32 = 17;
/// Spline degree.
pub const DEGREE: usize = 3;
/// End of the valid span [0, `SPAN_S`] of the spline, equal to the label's duration (s).
pub const SPAN_S: f64 = 2.1;

/// Sample offsets from t = 0 of the reference points: round(τ_j·50), τ_j = (j − 1)·0.15 s,
/// rounded half to even as the LfLH code's numpy does.
pub const REFERENCE_OFFSETS: [i32; NUM_CONTROL_POINTS] = [
    -8, 0, 8, 15, 22, 30, 38, 45, 52, 60, 68, 75, 82, 90, 98, 105, 112,
];

/// The time τ_j at which control point j's basis function peaks (s).
pub fn reference_time(j: usize) -> f64 {
    (j as f64 - 1.0) * KNOT_DT
}

/// The knot t_k (s), for k = [`KNOT_FIRST`] … [`KNOT_LAST`].
pub fn knot(k: i32) -> f64 {
    k as f64 * KNOT_DT
}

/// The 106 label times k·0.02 s, k = 0 … 105.
pub fn label_times() -> Vec<f64> {
    (0..LABEL_LEN).map(|k| k as f64 * DT).collect()
}

/// A plan window: 121 samples around t = 0 in the body frame at t = 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    /// Index in the recording of the sample at t = 0.
    pub index: usize,
    /// World pose of the robot at t = 0 (the frame everything else is in).
    pub origin: Pose2,
    /// True when the window was mirrored by [`Window::flipped_y`].
    pub flipped: bool,
    /// Positions, body frame at t = 0 (m); entry k is at t = (k − 8)·0.02 s.
    pub pos: Vec<Vec2>,
    /// Velocities rotated into the body frame at t = 0 (m/s).
    pub vel: Vec<Vec2>,
    /// Measured body-frame (v, ω) of each sample.
    pub twist: Vec<Twist>,
    /// Commanded (v, ω) of each sample.
    pub cmd: Vec<Twist>,
}

impl Window {
    /// The window with t = 0 at sample `i`, or `None` when its 121 samples do not all lie
    /// inside one segment of the recording.
    pub fn cut(rec: &Recording, i: usize) -> Option<Window> {
        if i < WINDOW_BEFORE || i + WINDOW_AFTER >= rec.len() {
            return None;
        }
        let s = &rec.samples()[i - WINDOW_BEFORE..=i + WINDOW_AFTER];
        // Every step is one grid step or a gap of at least two, so the 120 steps span exactly
        // 120 grid steps only when none of them is a gap.
        let span = s[WINDOW_LEN - 1].t - s[0].t;
        if span > (WINDOW_LEN - 1) as f64 * DT + WINDOW_LEN as f64 * GRID_TOLERANCE {
            return None;
        }
        let origin = rec.samples()[i].pose;
        let pos = s
            .iter()
            .map(|x| origin.inverse_transform_point(x.pose.position()))
            .collect();
        // World velocity of a unicycle is v along its heading; rotated into the frame at t = 0
        // that is v along the heading difference.
        let vel = s
            .iter()
            .map(|x| Vec2::from_angle(x.pose.yaw - origin.yaw) * x.vel.v)
            .collect();
        Some(Window {
            index: i,
            origin,
            flipped: false,
            pos,
            vel,
            twist: s.iter().map(|x| x.vel).collect(),
            cmd: s.iter().map(|x| x.cmd).collect(),
        })
    }

    /// Time of window entry `k` relative to t = 0 (s).
    pub fn time(k: usize) -> f64 {
        (k as f64 - WINDOW_BEFORE as f64) * DT
    }

    /// The encoder input: 4 × 121 values, row-major (channel first): x, y, vx, vy.
    pub fn encoder_input(&self) -> Vec<f64> {
        let mut out = Vec::with_capacity(ENCODER_CHANNELS * WINDOW_LEN);
        out.extend(self.pos.iter().map(|p| p.x));
        out.extend(self.pos.iter().map(|p| p.y));
        out.extend(self.vel.iter().map(|v| v.x));
        out.extend(self.vel.iter().map(|v| v.y));
        out
    }

    /// The 17 reference points: positions at t = 0 + [`REFERENCE_OFFSETS`] samples.
    pub fn reference_points(&self) -> [Vec2; NUM_CONTROL_POINTS] {
        REFERENCE_OFFSETS.map(|o| self.pos[(o + WINDOW_BEFORE as i32) as usize])
    }

    /// Label positions: the 106 samples at t = 0 … 2.1 s.
    pub fn label_pos(&self) -> &[Vec2] {
        &self.pos[WINDOW_BEFORE..WINDOW_BEFORE + LABEL_LEN]
    }

    /// Label velocities (same samples as [`Window::label_pos`]).
    pub fn label_vel(&self) -> &[Vec2] {
        &self.vel[WINDOW_BEFORE..WINDOW_BEFORE + LABEL_LEN]
    }

    /// Label (v, ω) as measured.
    pub fn label_twist(&self) -> &[Twist] {
        &self.twist[WINDOW_BEFORE..WINDOW_BEFORE + LABEL_LEN]
    }

    /// The command at t = 0 (what a planner trained on this window should output).
    pub fn command(&self) -> Twist {
        self.cmd[WINDOW_BEFORE]
    }

    /// The mirror image across the body x axis: y and vy negated, yaw rates negated. This is
    /// LfLH's y-flip augmentation (applied with probability 0.5 while training).
    pub fn flipped_y(&self) -> Window {
        let flip = |v: &Vec2| Vec2::new(v.x, -v.y);
        let flip_tw = |t: &Twist| Twist::new(t.v, -t.omega);
        Window {
            index: self.index,
            origin: self.origin,
            flipped: !self.flipped,
            pos: self.pos.iter().map(flip).collect(),
            vel: self.vel.iter().map(flip).collect(),
            twist: self.twist.iter().map(flip_tw).collect(),
            cmd: self.cmd.iter().map(flip_tw).collect(),
        }
    }
}

/// Indices of every sample at which a full window can be cut (N − 120 of them for a recording
/// of N samples without gaps).
pub fn window_indices(rec: &Recording) -> Vec<usize> {
    rec.segments()
        .into_iter()
        .filter(|s| s.len() >= WINDOW_LEN)
        .flat_map(|s| s.start + WINDOW_BEFORE..s.end - WINDOW_AFTER)
        .collect()
}

/// Every window of a recording, in order.
pub fn windows(rec: &Recording) -> impl Iterator<Item = Window> + '_ {
    window_indices(rec)
        .into_iter()
        .map(|i| Window::cut(rec, i).expect("a window index"))
}

/// A dense row-major matrix of `f64`.
#[derive(Debug, Clone, PartialEq)]
pub struct Matrix {
    /// Number of rows.
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
    /// Entries, row after row: entry (r, c) is `data[r * cols + c]`.
    pub data: Vec<f64>,
}

impl Matrix {
    /// A matrix of zeros.
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Matrix {
            rows,
            cols,
            data: vec![0.0; rows * cols],
        }
    }

    /// Entry (r, c).
    #[inline]
    pub fn get(&self, r: usize, c: usize) -> f64 {
        self.data[r * self.cols + c]
    }

    /// Row r.
    pub fn row(&self, r: usize) -> &[f64] {
        &self.data[r * self.cols..(r + 1) * self.cols]
    }

    /// The matrix times a column of points (one per column of the matrix): row r gives
    /// Σ_c M(r, c)·p_c.
    pub fn apply(&self, points: &[Vec2]) -> Vec<Vec2> {
        assert_eq!(points.len(), self.cols, "one point per column");
        (0..self.rows)
            .map(|r| {
                self.row(r)
                    .iter()
                    .zip(points)
                    .fold(Vec2::ZERO, |acc, (&w, &p)| acc + p * w)
            })
            .collect()
    }
}

/// The four active cubic basis functions at time `t` ∈ [0, 2.1]: the index of the first
/// active control point and, for each derivative order 0, 1, 2, the four weights.
///
/// This is the closed form of the uniform cubic B-spline on one knot interval, with the
/// local coordinate u = (t − t_s)/Δ.
pub fn cubic_basis_at(t: f64) -> (usize, [[f64; 4]; 3]) {
    let last = NUM_CONTROL_POINTS - 4;
    let x = (t / KNOT_DT).max(0.0);
    // t = 2.1 ends the last interval rather than starting one past the span.
    let s = (x.floor() as usize).min(last);
    let u = x - s as f64;
    let (u2, u3, m) = (u * u, u * u * u, 1.0 - u);
    let value = [
        m * m * m / 6.0,
        (3.0 * u3 - 6.0 * u2 + 4.0) / 6.0,
        (-3.0 * u3 + 3.0 * u2 + 3.0 * u + 1.0) / 6.0,
        u3 / 6.0,
    ];
    let d1 = [
        -m * m / 2.0 / KNOT_DT,
        (3.0 * u2 - 4.0 * u) / 2.0 / KNOT_DT,
        (-3.0 * u2 + 2.0 * u + 1.0) / 2.0 / KNOT_DT,
        u2 / 2.0 / KNOT_DT,
    ];
    let h2 = KNOT_DT * KNOT_DT;
    let d2 = [m / h2, (3.0 * u - 2.0) / h2, (1.0 - 3.0 * u) / h2, u / h2];
    (s, [value, d1, d2])
}

/// The spline basis and its first two time derivatives at a list of times.
#[derive(Debug, Clone, PartialEq)]
pub struct SplineBasis {
    /// The times (s), one per row.
    pub times: Vec<f64>,
    /// Basis values: positions = `value` · C (rows × 17).
    pub value: Matrix,
    /// First derivative (1/s): velocities = `d1` · C.
    pub d1: Matrix,
    /// Second derivative (1/s²): accelerations = `d2` · C.
    pub d2: Matrix,
}

impl SplineBasis {
    /// The basis at the 106 label times (0, 0.02, …, 2.1 s): 106 × 17 matrices.
    pub fn label() -> Self {
        Self::at_times(&label_times())
    }

    /// The basis at arbitrary times, each within the valid span [0, 2.1] s.
    ///
    /// # Panics
    /// When a time lies outside the span (by more than rounding error).
    pub fn at_times(times: &[f64]) -> Self {
        let n = times.len();
        let mut m = [
            Matrix::zeros(n, NUM_CONTROL_POINTS),
            Matrix::zeros(n, NUM_CONTROL_POINTS),
            Matrix::zeros(n, NUM_CONTROL_POINTS),
        ];
        for (r, &t) in times.iter().enumerate() {
            assert!(
                (-1e-9..=SPAN_S + 1e-9).contains(&t),
                "time {t} s is outside the spline's valid span [0, {SPAN_S}] s"
            );
            let (s, w) = cubic_basis_at(t);
            for (order, weights) in w.iter().enumerate() {
                for (a, &wa) in weights.iter().enumerate() {
                    m[order].data[r * NUM_CONTROL_POINTS + s + a] = wa;
                }
            }
        }
        let [value, d1, d2] = m;
        SplineBasis {
            times: times.to_vec(),
            value,
            d1,
            d2,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::Pose2;
    use crate::recording::Sample;
    use crate::rng::rng_for;
    use rand::RngExt;

    /// The knot vector t_0 … t_20 of the spline (array index m ↔ knot m − 3).
    fn knots() -> Vec<f64> {
        (KNOT_FIRST..=KNOT_LAST).map(knot).collect()
    }

    /// Cox–de Boor recursion for the B-spline basis function N_{j,p}(t) on a general knot
    /// vector: the textbook definition, independent of the uniform closed form. The knot
    /// vector runs past 2.1 s, so half-open intervals cover the end of the span too.
    fn cox_de_boor(k: &[f64], j: usize, p: usize, t: f64) -> f64 {
        if p == 0 {
            return if k[j] <= t && t < k[j + 1] { 1.0 } else { 0.0 };
        }
        let mut out = 0.0;
        let d1 = k[j + p] - k[j];
        if d1 > 0.0 {
            out += (t - k[j]) / d1 * cox_de_boor(k, j, p - 1, t);
        }
        let d2 = k[j + p + 1] - k[j + 1];
        if d2 > 0.0 {
            out += (k[j + p + 1] - t) / d2 * cox_de_boor(k, j + 1, p - 1, t);
        }
        out
    }

    /// de Boor's algorithm: the point of the degree-`p` spline with knots `k` and control
    /// points `c` at time `t` (in interval [k[s], k[s+1]) with p ≤ s < len(c)).
    fn de_boor(k: &[f64], c: &[Vec2], p: usize, t: f64) -> Vec2 {
        let mut s = p;
        while s + 1 < c.len() && t >= k[s + 1] {
            s += 1;
        }
        let mut d: Vec<Vec2> = (0..=p).map(|r| c[r + s - p]).collect();
        for r in 1..=p {
            for jj in (r..=p).rev() {
                let i = jj + s - p;
                let a = (t - k[i]) / (k[i + p + 1 - r] - k[i]);
                d[jj] = d[jj - 1] * (1.0 - a) + d[jj] * a;
            }
        }
        d[p]
    }

    /// Control points of the derivative of a degree-`p` spline: p(C_{j+1} − C_j)/(t_{j+p+1} −
    /// t_{j+1}), a degree p − 1 spline on the knot vector without its first and last knot.
    fn hodograph(k: &[f64], c: &[Vec2], p: usize) -> (Vec<f64>, Vec<Vec2>) {
        let q = (0..c.len() - 1)
            .map(|j| (c[j + 1] - c[j]) * (p as f64 / (k[j + p + 1] - k[j + 1])))
            .collect();
        (k[1..k.len() - 1].to_vec(), q)
    }

    fn random_points(seed: u64) -> Vec<Vec2> {
        let mut rng = rng_for(seed, &[]);
        (0..NUM_CONTROL_POINTS)
            .map(|_| Vec2::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0)))
            .collect()
    }

    #[test]
    fn constants_follow_their_definitions() {
        assert_eq!(WINDOW_LEN, 121);
        assert_eq!(knots().len(), 21);
        assert_eq!(knots().len() - DEGREE - 1, NUM_CONTROL_POINTS);
        // Valid span [t_3, t_17] of the knot vector = [0, 2.1], 106 samples at 50 Hz.
        assert!((knots()[DEGREE] - 0.0).abs() < 1e-12);
        assert!((knots()[NUM_CONTROL_POINTS] - SPAN_S).abs() < 1e-12);
        assert!((label_times()[LABEL_LEN - 1] - SPAN_S).abs() < 1e-12);
        // Reference indices: τ_j·50 = 7.5·(j − 1) exactly, rounded half to even.
        for (j, &o) in REFERENCE_OFFSETS.iter().enumerate() {
            assert_eq!(
                (7.5 * (j as f64 - 1.0)).round_ties_even() as i32,
                o,
                "j = {j}"
            );
            assert!((reference_time(j) * 50.0 - o as f64).abs() <= 0.5 + 1e-9);
        }
        // The window reaches exactly the first and last reference point.
        assert_eq!(REFERENCE_OFFSETS[0], -(WINDOW_BEFORE as i32));
        assert_eq!(REFERENCE_OFFSETS[16], WINDOW_AFTER as i32);
    }

    #[test]
    fn basis_matches_cox_de_boor() {
        let k = knots();
        let b = SplineBasis::label();
        assert_eq!((b.value.rows, b.value.cols), (106, 17));
        let mut times = label_times();
        times.extend([0.0, 0.149_999, 0.15, 1.234_567, 2.099_999, 2.1]);
        let extra = SplineBasis::at_times(&times);
        for (r, &t) in times.iter().enumerate() {
            let mut sum = 0.0;
            for j in 0..NUM_CONTROL_POINTS {
                let truth = cox_de_boor(&k, j, 3, t);
                assert!(
                    (extra.value.get(r, j) - truth).abs() < 1e-12,
                    "t = {t}, j = {j}: {} vs {truth}",
                    extra.value.get(r, j)
                );
                sum += extra.value.get(r, j);
            }
            assert!((sum - 1.0).abs() < 1e-12, "partition of unity at {t}");
        }
        // Each control point's basis function peaks at its reference time.
        for j in 1..NUM_CONTROL_POINTS - 1 {
            let tau = reference_time(j);
            if (0.0..=SPAN_S).contains(&tau) {
                let at = |t: f64| cox_de_boor(&k, j, 3, t);
                assert!(
                    at(tau) > at(tau - 0.01) && at(tau) > at(tau + 0.01),
                    "j = {j}"
                );
            }
        }
    }

    #[test]
    fn matrices_reproduce_de_boor_and_its_derivatives() {
        let k = knots();
        let b = SplineBasis::label();
        for seed in 0..5 {
            let c = random_points(seed);
            let (k1, c1) = hodograph(&k, &c, 3);
            let (k2, c2) = hodograph(&k1, &c1, 2);
            let pos = b.value.apply(&c);
            let vel = b.d1.apply(&c);
            let acc = b.d2.apply(&c);
            for (r, &t) in b.times.iter().enumerate() {
                let p = de_boor(&k, &c, 3, t);
                let v = de_boor(&k1, &c1, 2, t);
                let a = de_boor(&k2, &c2, 1, t);
                assert!(pos[r].dist(p) < 1e-12, "pos at {t}: {:?} vs {p:?}", pos[r]);
                assert!(vel[r].dist(v) < 1e-10, "vel at {t}: {:?} vs {v:?}", vel[r]);
                assert!(acc[r].dist(a) < 1e-9, "acc at {t}: {:?} vs {a:?}", acc[r]);
            }
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let c = random_points(11);
        let h = 1e-5;
        // Away from knots: the third derivative jumps there, which spoils the central difference.
        for &t in &[0.01, 0.31, 0.77, 1.52, 2.09] {
            let b = SplineBasis::at_times(&[t - h, t, t + h]);
            let p = b.value.apply(&c);
            let v = b.d1.apply(&c);
            let a = b.d2.apply(&c);
            let fd_v = (p[2] - p[0]) / (2.0 * h);
            let fd_a = (v[2] - v[0]) / (2.0 * h);
            assert!(fd_v.dist(v[1]) < 1e-6, "{t}");
            assert!(fd_a.dist(a[1]) < 1e-5, "{t}");
        }
    }

    /// A robot on a circle of radius v/ω from a rotated, shifted start: an analytic truth
    /// for the body-frame transform.
    fn arc_recording(n: usize, v: f64, w: f64) -> Recording {
        let start = Pose2::new(3.0, -2.0, 2.5);
        let samples = (0..n)
            .map(|k| {
                let t = k as f64 * DT;
                let r = v / w;
                let local = Vec2::new(r * (w * t).sin(), r * (1.0 - (w * t).cos()));
                let p = start.transform_point(local);
                Sample {
                    t,
                    pose: Pose2::new(p.x, p.y, crate::wrap_angle(start.yaw + w * t)),
                    vel: Twist::new(v, w),
                    cmd: Twist::new(v, w + 0.01 * k as f64),
                }
            })
            .collect();
        Recording::new(samples).unwrap()
    }

    #[test]
    fn windows_are_in_the_body_frame_at_t0() {
        let (v, w) = (0.8, 0.9);
        let rec = arc_recording(300, v, w);
        assert_eq!(window_indices(&rec).len(), 300 - 121 + 1);
        assert_eq!(windows(&rec).count(), 300 - 121 + 1);
        let win = Window::cut(&rec, 50).unwrap();
        assert_eq!(win.pos.len(), WINDOW_LEN);
        for k in 0..WINDOW_LEN {
            let t = Window::time(k);
            let r = v / w;
            let p = Vec2::new(r * (w * t).sin(), r * (1.0 - (w * t).cos()));
            let u = Vec2::new(v * (w * t).cos(), v * (w * t).sin());
            assert!(win.pos[k].dist(p) < 1e-9, "pos {k}");
            assert!(win.vel[k].dist(u) < 1e-9, "vel {k}");
        }
        assert_eq!(win.pos[WINDOW_BEFORE], Vec2::ZERO);
        assert_eq!(win.command(), rec.samples()[50].cmd);
        assert_eq!(win.label_pos().len(), LABEL_LEN);
        assert_eq!(win.label_pos()[105], win.pos[8 + 105]);
        assert_eq!(win.reference_points()[16], win.pos[120]);
        assert_eq!(win.reference_points()[2], win.pos[16]);
        let e = win.encoder_input();
        assert_eq!(e.len(), 4 * 121);
        assert_eq!(e[121 + 30], win.pos[30].y);
        assert_eq!(e[3 * 121 + 120], win.vel[120].y);
        // Windows that would reach outside the recording are not cut.
        assert!(Window::cut(&rec, 7).is_none());
        assert!(Window::cut(&rec, 8).is_some());
        assert!(Window::cut(&rec, 300 - 113).is_some());
        assert!(Window::cut(&rec, 300 - 112).is_none());
    }

    #[test]
    fn windows_never_span_a_gap() {
        let mut s = arc_recording(400, 0.5, 0.3).samples().to_vec();
        s.drain(200..210);
        let rec = Recording::new(s).unwrap();
        assert_eq!(rec.segments(), vec![0..200, 200..390]);
        let idx = window_indices(&rec);
        assert_eq!(idx.len(), (200 - 120) + (190 - 120));
        assert!(idx.iter().all(|&i| i + 112 < 200 || i >= 208));
        assert!(Window::cut(&rec, 150).is_none());
        // `cut` and `window_indices` agree on every sample.
        for i in 0..rec.len() {
            assert_eq!(Window::cut(&rec, i).is_some(), idx.contains(&i), "{i}");
        }
    }

    #[test]
    fn y_flip_is_the_mirror_image() {
        // Turning left mirrored is turning right: compare with the recording of the mirrored
        // motion, not with the flip formula.
        let left = Window::cut(&arc_recording(200, 0.7, 0.6), 60).unwrap();
        let right = Window::cut(&arc_recording(200, 0.7, -0.6), 60).unwrap();
        let f = left.flipped_y();
        assert!(f.flipped);
        for k in 0..WINDOW_LEN {
            assert!(f.pos[k].dist(right.pos[k]) < 1e-9);
            assert!(f.vel[k].dist(right.vel[k]) < 1e-9);
            assert!((f.twist[k].omega - right.twist[k].omega).abs() < 1e-12);
        }
        assert_eq!(f.flipped_y(), left);
    }
}
