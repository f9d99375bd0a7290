//! The hallucination decoder: LfLH's convex B-spline re-planner, solved exactly and
//! differentiated implicitly at its optimum.
//!
//! Given the recorded plan's reference points r₀…r₁₆ and obstacles (a start position and a
//! velocity each, and a radius or semi-axes), it re-plans the 17 control points C to minimise
//!
//! ```text
//! J(C) = λs Σ‖Δ²C‖² + λs Σ‖Δ³C‖²                                       smoothness
//!      + λc Σᵢⱼ aᵢⱼ max(0, c − (⟨Cⱼ, dᵢⱼ⟩ − qᵢⱼ))²                      collision
//!      + λf Σ max(0, |ΔC|/Δ − v_max)²/Δ² + λf Σ max(0, |Δ²C|/Δ² − a_max)²   feasibility
//! ```
//!
//! with C₀ = r₀ and C₁₆ = r₁₆ fixed; the obstacle centre at control point j is
//! oᵢⱼ = p0ᵢ + vᵢ·τⱼ (τⱼ = (j − 1)Δ), dᵢⱼ the unit direction from it to rⱼ, and qᵢⱼ = ⟨oᵢⱼ, dᵢⱼ⟩ +
//! ρᵢⱼ the supporting half-plane's offset (`shared/formats/decoder.md` states it in full).
//!
//! Every term is a weighted square of an affine function of C, the hinge terms only where
//! that function is positive, so J is convex, C¹ and piecewise quadratic. A semi-smooth
//! Newton method finds the exact minimiser: on the current set of active hinges J is a
//! quadratic whose minimiser one Cholesky solve gives; a backtracking line search keeps J
//! decreasing; once a step leaves the active set unchanged the gradient is zero to rounding.
//! The 30 unknowns (15 free points × 2) make each solve a few microseconds.
//!
//! Gradients come from the implicit function theorem at the optimum, ∇_C J(C*; θ) = 0 with the
//! active set fixed: for an upstream gradient G = ∂L/∂C*, one more solve with the same
//! factor gives λ = H⁻¹G and ∂L/∂θ = −λᵀ ∂(∇_C J)/∂θ, chained through d, ρ and q to p0, v and
//! the radius or semi-axes. No iteration is unrolled.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Decoder constants (the LfLH 1 m/s configuration).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DecoderParams {
    /// Knot spacing Δ (s).
    pub knot_dt: f64,
    /// Clearance c between the plan and an obstacle surface (m).
    pub clearance: f64,
    /// Smoothness weight λs.
    pub lambda_smooth: f64,
    /// Collision weight λc.
    pub lambda_coll: f64,
    /// Feasibility weight λf.
    pub lambda_feas: f64,
    /// Speed limit per axis (m/s).
    pub v_max: f64,
    /// Acceleration limit per axis (m/s²).
    pub a_max: f64,
}

impl Default for DecoderParams {
    fn default() -> Self {
        DecoderParams {
            knot_dt: 0.15,
            clearance: 0.5,
            lambda_smooth: 1.0,
            lambda_coll: 0.1,
            lambda_feas: 1.0,
            v_max: 2.0,
            a_max: 10.0,
        }
    }
}

impl DecoderParams {
    /// Checks the values that the types cannot: a positive knot spacing (at most 10 s),
    /// positive speed and acceleration limits, a clearance ≥ 0, and weights ≥ 0 no larger
    /// than 1e6 (beyond that the Newton system overflows and the solution is no number);
    /// the smoothness weight must be positive (it keeps the system definite).
    pub fn validate(&self) -> Result<(), lflh_core::InvalidSetting> {
        let p = self;
        if !(p.knot_dt > 0.0 && p.knot_dt <= 10.0) {
            return Err(
                format!("decoder.knot_dt must be in (0, 10] s (got {:?})", p.knot_dt).into(),
            );
        }
        if !(p.v_max > 0.0 && p.v_max.is_finite() && p.a_max > 0.0 && p.a_max.is_finite()) {
            return Err(format!(
                "decoder.v_max and a_max must be positive (got {:?}, {:?})",
                p.v_max, p.a_max
            )
            .into());
        }
        if !(p.clearance >= 0.0 && p.clearance <= 10.0) {
            return Err(format!(
                "decoder.clearance must be in [0, 10] m (got {:?})",
                p.clearance
            )
            .into());
        }
        let weights = [
            ("lambda_smooth", p.lambda_smooth),
            ("lambda_coll", p.lambda_coll),
            ("lambda_feas", p.lambda_feas),
        ];
        for (name, w) in weights {
            if !(0.0..=1e6).contains(&w) {
                return Err(format!("decoder.{name} must be in [0, 1e6] (got {w:?})").into());
            }
        }
        if p.lambda_smooth <= 0.0 {
            return Err("decoder.lambda_smooth must be positive".into());
        }
        Ok(())
    }
}

/// An obstacle's shape.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// A circle of this radius.
    Circle(f64),
    /// An axis-aligned ellipse with these semi-axes.
    Ellipse([f64; 2]),
}

/// One obstacle of a decoder problem.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// Centre at τ = 0.
    pub p0: [f64; 2],
    /// Velocity (zero for static LfLH).
    pub v: [f64; 2],
    /// Shape.
    pub shape: Shape,
}

/// Gradient of the loss with respect to one obstacle's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ObstacleGrad {
    /// ∂L/∂p0.
    pub p0: [f64; 2],
    /// ∂L/∂v.
    pub v: [f64; 2],
    /// ∂L/∂radius (circles) or ∂L/∂(a, b) (ellipses, both entries).
    pub shape: [f64; 2],
}

/// Why a problem could not be solved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// Too few reference points.
    #[error("a problem needs at least 4 reference points, got {0}")]
    TooFewPoints(usize),
    /// NaN or infinity in the input.
    #[error("non-finite value in {0}")]
    NonFinite(String),
    /// A radius or semi-axis that is not positive.
    #[error("obstacle {0} has a non-positive size")]
    BadSize(usize),
    /// The Newton iteration did not settle (should not happen for valid input).
    #[error("the solver did not converge in {0} iterations")]
    NoConvergence(usize),
    /// The upstream gradient has the wrong number of rows.
    #[error("upstream gradient has {got} rows, expected {expected}")]
    UpstreamShape {
        /// Rows given.
        got: usize,
        /// Rows expected.
        expected: usize,
    },
}

/// A squared affine term w·h(x)² with h = Σ coef·x[idx] + f (at most four entries).
#[derive(Debug, Clone, Copy)]
struct Row {
    idx: [u16; 4],
    coef: [f64; 4],
    len: u8,
    f: f64,
    w: f64,
    /// Hinge terms count only where h > 0.
    hinge: bool,
}

impl Row {
    #[inline]
    fn value(&self, x: &[f64]) -> f64 {
        let mut h = self.f;
        for k in 0..self.len as usize {
            h += self.coef[k] * x[self.idx[k] as usize];
        }
        h
    }
}

/// Which collision term a row is: obstacle i at control point j.
#[derive(Debug, Clone, Copy)]
struct CollisionInfo {
    obstacle: usize,
    point: usize,
    d: [f64; 2],
}

/// The result of one solve.
#[derive(Debug, Clone)]
pub struct Solution {
    /// All 17 control points (the end points equal the reference).
    pub control_points: Vec<[f64; 2]>,
    /// J at the optimum, constant terms included.
    pub objective: f64,
    /// aᵢⱼ: which obstacle/control-point pairs have an active collision term.
    pub active: Vec<Vec<bool>>,
    /// Newton iterations used.
    pub iterations: usize,
    /// Internal: the free variables, rows and collision bookkeeping for the backward pass.
    x: Vec<f64>,
    rows: Vec<Row>,
    coll: Vec<(usize, CollisionInfo)>,
    geometry: Vec<Vec<Geom>>,
}

/// Per (obstacle, control point) quantities the backward pass needs.
#[derive(Debug, Clone, Copy, Default)]
struct Geom {
    o: [f64; 2],
    /// ‖r − o‖ before the 1e-6 clamp.
    dist: f64,
    tau: f64,
}

const EPS: f64 = 1e-6;

fn radius_along(shape: &Shape, d: [f64; 2]) -> f64 {
    match *shape {
        Shape::Circle(r) => r,
        Shape::Ellipse([a, b]) => 1.0 / ((d[0] / a).powi(2) + (d[1] / b).powi(2)).sqrt().max(EPS),
    }
}

/// The decoder (any number ≥ 4 of control points; LfLH uses 17).
#[derive(Debug, Clone)]
pub struct Decoder {
    params: DecoderParams,
}

impl Solution {
    /// Which hinge terms (collision and feasibility) are active at the optimum, in a fixed
    /// order. The solution is a smooth function of the inputs wherever this pattern does not
    /// change, which is what finite-difference checks need to know.
    pub fn pattern(&self) -> Vec<bool> {
        self.rows
            .iter()
            .filter(|r| r.hinge)
            .map(|r| r.value(&self.x) > 0.0)
            .collect()
    }
}

impl Decoder {
    /// A decoder with the given constants. Panics with the validation message on constants
    /// that [`DecoderParams::validate`] refuses; [`Decoder::try_new`] returns it instead.
    pub fn new(params: DecoderParams) -> Self {
        Self::try_new(params).unwrap_or_else(|e| panic!("invalid decoder parameters: {e}"))
    }

    /// [`Decoder::new`], with invalid constants returned as their validation message.
    pub fn try_new(params: DecoderParams) -> Result<Self, lflh_core::InvalidSetting> {
        params.validate()?;
        Ok(Decoder { params })
    }

    /// Its constants.
    pub fn params(&self) -> &DecoderParams {
        &self.params
    }

    fn check(&self, reference: &[[f64; 2]], obstacles: &[Obstacle]) -> Result<(), DecodeError> {
        if reference.len() < 4 {
            return Err(DecodeError::TooFewPoints(reference.len()));
        }
        if reference.iter().flatten().any(|v| !v.is_finite()) {
            return Err(DecodeError::NonFinite("reference".into()));
        }
        for (i, o) in obstacles.iter().enumerate() {
            let size = match o.shape {
                Shape::Circle(r) => [r, r],
                Shape::Ellipse(ab) => ab,
            };
            if o.p0.iter().chain(&o.v).chain(&size).any(|v| !v.is_finite()) {
                return Err(DecodeError::NonFinite(format!("obstacle {i}")));
            }
            if size.iter().any(|&s| s <= 0.0) {
                return Err(DecodeError::BadSize(i));
            }
        }
        Ok(())
    }

    /// Solves one problem: the rows of the objective for this reference and these obstacles
    /// ([`Decoder::rows`]), minimised by semi-smooth Newton from the straight line between the
    /// end points ([`minimise`]).
    pub fn solve(
        &self,
        reference: &[[f64; 2]],
        obstacles: &[Obstacle],
    ) -> Result<Solution, DecodeError> {
        self.check(reference, obstacles)?;
        let k = reference.len();
        let Objective {
            rows,
            constant,
            active,
            geometry,
            coll,
        } = self.rows(reference, obstacles);
        let (r0, rl) = (reference[0], reference[k - 1]);
        let mut x0 = vec![0.0; 2 * (k - 2)];
        for j in 1..k - 1 {
            let f = j as f64 / (k - 1) as f64;
            for a in 0..2 {
                x0[2 * (j - 1) + a] = r0[a] + f * (rl[a] - r0[a]);
            }
        }
        let (x, iterations) = minimise(&rows, x0)?;
        let mut cp = reference.to_vec();
        for j in 1..k - 1 {
            cp[j] = [x[2 * (j - 1)], x[2 * (j - 1) + 1]];
        }
        let objective = objective(&rows, &x) + constant;
        Ok(Solution {
            control_points: cp,
            objective,
            active,
            iterations,
            x,
            rows,
            coll,
            geometry,
        })
    }

    /// The objective of one (checked) problem as rows over the free control points
    /// (x = (C₁ₓ, C₁ᵧ, …, C₁₅ₓ, C₁₅ᵧ)): smoothness, the speed and acceleration hinges, and a
    /// collision half-plane for each obstacle and control point that the straight line between
    /// the end points brings within the obstacle's radius plus the clearance (the active
    /// pairs aᵢⱼ). Terms of the fixed end points alone are summed into the constant.
    fn rows(&self, reference: &[[f64; 2]], obstacles: &[Obstacle]) -> Objective {
        let p = &self.params;
        let k = reference.len();
        // Variable index of control point j, axis a (None for the fixed end points).
        let var = |j: usize, a: usize| -> Option<u16> {
            (j >= 1 && j <= k - 2).then(|| (2 * (j - 1) + a) as u16)
        };
        let mut rows: Vec<Row> = Vec::with_capacity(8 * k + obstacles.len() * k);
        let mut constant = 0.0;
        // Adds Σ coef·C[j, a] + f as a row, folding fixed points into f.
        let push = |terms: &[(usize, usize, f64)],
                    f: f64,
                    w: f64,
                    hinge: bool,
                    rows: &mut Vec<Row>,
                    constant: &mut f64| {
            let mut r = Row {
                idx: [0; 4],
                coef: [0.0; 4],
                len: 0,
                f,
                w,
                hinge,
            };
            for &(j, a, c) in terms {
                match var(j, a) {
                    Some(v) => {
                        r.idx[r.len as usize] = v;
                        r.coef[r.len as usize] = c;
                        r.len += 1;
                    }
                    None => r.f += c * reference[j][a],
                }
            }
            if r.len == 0 {
                // No free variable: a constant of the objective.
                let h = r.f;
                if !hinge || h > 0.0 {
                    *constant += w * h * h;
                }
            } else {
                rows.push(r);
            }
        };
        let dt = p.knot_dt;
        for a in 0..2 {
            for j in 0..k - 2 {
                push(
                    &[(j, a, 1.0), (j + 1, a, -2.0), (j + 2, a, 1.0)],
                    0.0,
                    p.lambda_smooth,
                    false,
                    &mut rows,
                    &mut constant,
                );
            }
            for j in 0..k.saturating_sub(3) {
                push(
                    &[
                        (j, a, -1.0),
                        (j + 1, a, 3.0),
                        (j + 2, a, -3.0),
                        (j + 3, a, 1.0),
                    ],
                    0.0,
                    p.lambda_smooth,
                    false,
                    &mut rows,
                    &mut constant,
                );
            }
            // Speed: max(0, ±u/Δ − v_max)²/Δ² with u = C[j+1] − C[j].
            for j in 0..k - 1 {
                for s in [1.0, -1.0] {
                    push(
                        &[(j, a, -s / dt), (j + 1, a, s / dt)],
                        -p.v_max,
                        p.lambda_feas / (dt * dt),
                        true,
                        &mut rows,
                        &mut constant,
                    );
                }
            }
            // Acceleration: max(0, ±Δ²C/Δ² − a_max)².
            for j in 0..k - 2 {
                for s in [1.0, -1.0] {
                    let c = s / (dt * dt);
                    push(
                        &[(j, a, c), (j + 1, a, -2.0 * c), (j + 2, a, c)],
                        -p.a_max,
                        p.lambda_feas,
                        true,
                        &mut rows,
                        &mut constant,
                    );
                }
            }
        }
        // Collision half-planes.
        let (r0, rl) = (reference[0], reference[k - 1]);
        let mut active = vec![vec![false; k]; obstacles.len()];
        let mut geometry = vec![vec![Geom::default(); k]; obstacles.len()];
        let mut coll = Vec::new();
        for (i, ob) in obstacles.iter().enumerate() {
            for j in 0..k {
                let tau = (j as f64 - 1.0) * dt;
                let o = [ob.p0[0] + ob.v[0] * tau, ob.p0[1] + ob.v[1] * tau];
                let diff = [reference[j][0] - o[0], reference[j][1] - o[1]];
                let dist = diff[0].hypot(diff[1]);
                let d = [diff[0] / dist.max(EPS), diff[1] / dist.max(EPS)];
                geometry[i][j] = Geom { o, dist, tau };
                // Activity from the straight line between the end points.
                let f = j as f64 / (k - 1) as f64;
                let l = [r0[0] + f * (rl[0] - r0[0]), r0[1] + f * (rl[1] - r0[1])];
                let lo = [l[0] - o[0], l[1] - o[1]];
                let ln = lo[0].hypot(lo[1]);
                let dir = [lo[0] / ln.max(EPS), lo[1] / ln.max(EPS)];
                if ln > radius_along(&ob.shape, dir) + p.clearance {
                    continue;
                }
                active[i][j] = true;
                let q = o[0] * d[0] + o[1] * d[1] + radius_along(&ob.shape, d);
                let before = rows.len();
                push(
                    &[(j, 0, -d[0]), (j, 1, -d[1])],
                    p.clearance + q,
                    p.lambda_coll,
                    true,
                    &mut rows,
                    &mut constant,
                );
                if rows.len() > before {
                    coll.push((
                        rows.len() - 1,
                        CollisionInfo {
                            obstacle: i,
                            point: j,
                            d,
                        },
                    ));
                }
            }
        }
        Objective {
            rows,
            constant,
            active,
            geometry,
            coll,
        }
    }

    /// ∂L/∂(obstacle parameters) for an upstream gradient ∂L/∂C* (one row per control point;
    /// the rows of the fixed end points are ignored).
    pub fn backward(
        &self,
        obstacles: &[Obstacle],
        sol: &Solution,
        upstream: &[[f64; 2]],
    ) -> Result<Vec<ObstacleGrad>, DecodeError> {
        let k = sol.control_points.len();
        if upstream.len() != k {
            return Err(DecodeError::UpstreamShape {
                got: upstream.len(),
                expected: k,
            });
        }
        if upstream.iter().flatten().any(|v| !v.is_finite()) {
            return Err(DecodeError::NonFinite("upstream".into()));
        }
        let n = sol.x.len();
        let mut hess = vec![0.0; n * n];
        let mut grad = vec![0.0; n];
        assemble(&sol.rows, &sol.x, n, &mut hess, &mut grad);
        cholesky(&mut hess, n);
        let mut lam: Vec<f64> = (1..k - 1).flat_map(|j| upstream[j]).collect();
        cholesky_solve(&hess, n, &mut lam);
        let mut out = vec![ObstacleGrad::default(); obstacles.len()];
        for &(ri, info) in &sol.coll {
            let row = &sol.rows[ri];
            let h = row.value(&sol.x);
            if h <= 0.0 {
                continue;
            }
            let j = info.point;
            let c = sol.control_points[j];
            let lj = [lam[2 * (j - 1)], lam[2 * (j - 1) + 1]];
            let d = info.d;
            let w = row.w;
            let ld = lj[0] * d[0] + lj[1] * d[1];
            // The term's gradient is −2w·h·d at Cⱼ with h = b − ⟨d, Cⱼ⟩, b = c + q. With
            // φ = λᵀ∇J, ∂L/∂θ = −∂φ/∂θ gives ∂L/∂b = 2w⟨λⱼ, d⟩ and, holding d as a free
            // symbol, ∂L/∂d = 2w(h·λⱼ − ⟨λⱼ, d⟩·Cⱼ).
            let g_b = 2.0 * w * ld;
            let mut g_d = [
                2.0 * w * (h * lj[0] - ld * c[0]),
                2.0 * w * (h * lj[1] - ld * c[1]),
            ];
            let ob = &obstacles[info.obstacle];
            let geo = sol.geometry[info.obstacle][j];
            let g = &mut out[info.obstacle];
            // q = ⟨o, d⟩ + ρ(d).
            g_d[0] += g_b * geo.o[0];
            g_d[1] += g_b * geo.o[1];
            let mut g_o = [g_b * d[0], g_b * d[1]];
            match ob.shape {
                Shape::Circle(_) => g.shape[0] += g_b,
                Shape::Ellipse([a, b]) => {
                    let s = ((d[0] / a).powi(2) + (d[1] / b).powi(2)).sqrt();
                    if s > EPS {
                        let s3 = s * s * s;
                        g_d[0] += g_b * (-d[0] / (a * a * s3));
                        g_d[1] += g_b * (-d[1] / (b * b * s3));
                        g.shape[0] += g_b * d[0] * d[0] / (a * a * a * s3);
                        g.shape[1] += g_b * d[1] * d[1] / (b * b * b * s3);
                    }
                }
            }
            // d = (r − o)/max(‖r − o‖, ε): ∂d/∂o = −(I − ddᵀ)/‖r − o‖, or −I/ε when clamped.
            if geo.dist > EPS {
                let dot = g_d[0] * d[0] + g_d[1] * d[1];
                g_o[0] -= (g_d[0] - dot * d[0]) / geo.dist;
                g_o[1] -= (g_d[1] - dot * d[1]) / geo.dist;
            } else {
                g_o[0] -= g_d[0] / EPS;
                g_o[1] -= g_d[1] / EPS;
            }
            // o = p0 + v·τ.
            for a in 0..2 {
                g.p0[a] += g_o[a];
                g.v[a] += g_o[a] * geo.tau;
            }
        }
        Ok(out)
    }

    /// Solves many problems in parallel (rayon), each independently.
    pub fn solve_batch(
        &self,
        problems: &[(Vec<[f64; 2]>, Vec<Obstacle>)],
    ) -> Vec<Result<Solution, DecodeError>> {
        problems.par_iter().map(|(r, o)| self.solve(r, o)).collect()
    }
}

/// The objective's rows, their constant, and the bookkeeping of the collision terms.
struct Objective {
    rows: Vec<Row>,
    constant: f64,
    active: Vec<Vec<bool>>,
    geometry: Vec<Vec<Geom>>,
    coll: Vec<(usize, CollisionInfo)>,
}

/// Σ w·h(x)² over the rows, a hinge row only where h > 0 (without the constant).
fn objective(rows: &[Row], x: &[f64]) -> f64 {
    rows.iter()
        .map(|r| {
            let h = r.value(x);
            if !r.hinge || h > 0.0 {
                r.w * h * h
            } else {
                0.0
            }
        })
        .sum::<f64>()
}

/// Minimises [`objective`] over x by semi-smooth Newton from `x`: on each piece (a fixed set
/// of hinges on) the objective is quadratic, its Newton step exact; a backtracking line search
/// keeps the objective falling. Returns the minimiser and the iterations used.
fn minimise(rows: &[Row], mut x: Vec<f64>) -> Result<(Vec<f64>, usize), DecodeError> {
    let n = x.len();
    let mut hess = vec![0.0; n * n];
    let mut grad = vec![0.0; n];
    let mut step = vec![0.0; n];
    let mut trial = vec![0.0; n];
    let max_iter = 100;
    let mut iterations = 0;
    let mut j_cur = objective(rows, &x);
    let scale = 1.0 + rows.iter().map(|r| r.w).sum::<f64>();
    loop {
        if iterations >= max_iter {
            return Err(DecodeError::NoConvergence(max_iter));
        }
        iterations += 1;
        assemble(rows, &x, n, &mut hess, &mut grad);
        let gmax = grad.iter().fold(0.0f64, |m, g| m.max(g.abs()));
        if gmax <= 1e-13 * scale {
            break;
        }
        cholesky(&mut hess, n);
        for (s, g) in step.iter_mut().zip(&grad) {
            *s = -g;
        }
        cholesky_solve(&hess, n, &mut step);
        let slope: f64 = grad.iter().zip(&step).map(|(g, s)| g * s).sum();
        let mut t = 1.0;
        let accepted = loop {
            for ((tr, xv), s) in trial.iter_mut().zip(&x).zip(&step) {
                *tr = xv + t * s;
            }
            let j_new = objective(rows, &trial);
            if j_new <= j_cur + 1e-4 * t * slope || t < 1e-12 {
                break j_new;
            }
            t *= 0.5;
        };
        let same_pieces = t == 1.0
            && rows
                .iter()
                .all(|r| !r.hinge || (r.value(&x) > 0.0) == (r.value(&trial) > 0.0));
        std::mem::swap(&mut x, &mut trial);
        let improvement = j_cur - accepted;
        j_cur = accepted;
        // A full Newton step that kept every hinge on its side lands on the exact
        // minimiser of that piece, which is then the global minimiser.
        if same_pieces || improvement.abs() <= 1e-16 * (1.0 + j_cur.abs()) {
            assemble(rows, &x, n, &mut hess, &mut grad);
            let gmax = grad.iter().fold(0.0f64, |m, g| m.max(g.abs()));
            if gmax <= 1e-9 * scale {
                break;
            }
        }
    }
    Ok((x, iterations))
}

/// Gradient and Gauss–Newton Hessian (exact here: every term is a square of an affine map)
/// of the active terms at `x`.
fn assemble(rows: &[Row], x: &[f64], n: usize, hess: &mut [f64], grad: &mut [f64]) {
    hess.fill(0.0);
    grad.fill(0.0);
    for r in rows {
        let h = r.value(x);
        if r.hinge && h <= 0.0 {
            continue;
        }
        let len = r.len as usize;
        for a in 0..len {
            let ia = r.idx[a] as usize;
            grad[ia] += 2.0 * r.w * h * r.coef[a];
            for b in 0..len {
                let ib = r.idx[b] as usize;
                hess[ia * n + ib] += 2.0 * r.w * r.coef[a] * r.coef[b];
            }
        }
    }
}

/// In-place Cholesky factorisation (lower triangle) of a symmetric positive definite matrix.
/// The smoothness terms make the Hessian positive definite whatever the active set; a tiny
/// diagonal floor guards against rounding.
fn cholesky(a: &mut [f64], n: usize) {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        let d = d.max(1e-300).sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
}

/// Solves L Lᵀ x = b in place with the factor from [`cholesky`].
fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[k * n + i] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(terms: &[(u16, f64)], f: f64, w: f64, hinge: bool) -> Row {
        let mut r = Row {
            idx: [0; 4],
            coef: [0.0; 4],
            len: terms.len() as u8,
            f,
            w,
            hinge,
        };
        for (k, &(i, c)) in terms.iter().enumerate() {
            r.idx[k] = i;
            r.coef[k] = c;
        }
        r
    }

    /// Minimises Σ over `rows` with the hinges in `on` always counted and the others left out:
    /// a plain least-squares problem in three variables, solved by its normal equations.
    fn piece_minimiser(rows: &[Row], on: &[bool]) -> [f64; 3] {
        let (mut a, mut b) = ([[0.0f64; 3]; 3], [0.0f64; 3]);
        for (r, &o) in rows.iter().zip(on) {
            if r.hinge && !o {
                continue;
            }
            for p in 0..r.len as usize {
                let (i, ci) = (r.idx[p] as usize, r.coef[p]);
                b[i] -= r.w * ci * r.f;
                for q in 0..r.len as usize {
                    a[i][r.idx[q] as usize] += r.w * ci * r.coef[q];
                }
            }
        }
        // Cramer's rule on the 3 × 3 system.
        let det = |m: [[f64; 3]; 3]| {
            m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
                - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
        };
        let d = det(a);
        std::array::from_fn(|c| {
            let mut m = a;
            for r in 0..3 {
                m[r][c] = b[r];
            }
            det(m) / d
        })
    }

    /// The Newton loop against the exact minimiser of a small piecewise-quadratic problem
    /// (three variables, smooth rows that pull them apart and four hinges in their way),
    /// found by trying every set of active hinges: the minimiser of the one piece whose
    /// minimiser lies in its own region.
    #[test]
    fn minimise_finds_the_minimiser_of_every_piece_enumerated() {
        let rows = vec![
            row(&[(0, 1.0)], -3.0, 1.0, false),
            row(&[(1, 1.0)], 4.0, 2.0, false),
            row(&[(2, 1.0)], -0.5, 2.0, false),
            row(&[(0, 1.0), (1, -2.0), (2, 1.0)], 0.0, 0.5, false),
            // Hinges: x0 ≤ 1, x1 ≥ −1, x0 + x2 ≤ 1.2, x2 − x1 ≤ 0.8 (weighted, so soft).
            row(&[(0, 1.0)], -1.0, 50.0, true),
            row(&[(1, -1.0)], -1.0, 50.0, true),
            row(&[(0, 1.0), (2, 1.0)], -1.2, 30.0, true),
            row(&[(2, 1.0), (1, -1.0)], -0.8, 10.0, true),
        ];
        let hinges: Vec<usize> = (0..rows.len()).filter(|&i| rows[i].hinge).collect();
        let mut truth: Option<([f64; 3], f64)> = None;
        let mut consistent = 0;
        for mask in 0..1u32 << hinges.len() {
            let mut on = vec![false; rows.len()];
            for (b, &i) in hinges.iter().enumerate() {
                on[i] = mask >> b & 1 == 1;
            }
            let x = piece_minimiser(&rows, &on);
            let fits = hinges.iter().all(|&i| (rows[i].value(&x) > 0.0) == on[i]);
            if fits {
                consistent += 1;
                let j = objective(&rows, &x);
                if truth.is_none_or(|(_, best)| j < best) {
                    truth = Some((x, j));
                }
            }
        }
        let (want, j_want) = truth.expect("one piece holds its own minimiser");
        assert_eq!(consistent, 1, "a convex objective has one such piece");
        let (x, iterations) = minimise(&rows, vec![0.0; 3]).unwrap();
        for i in 0..3 {
            assert!((x[i] - want[i]).abs() < 1e-9, "{x:?} against {want:?}");
        }
        assert!((objective(&rows, &x) - j_want).abs() < 1e-12 * (1.0 + j_want));
        assert!(iterations < 20, "{iterations}");
        // Three of the four hinges are on at the optimum, none at its kink: the enumeration
        // tested a real active set.
        let on = hinges.iter().filter(|&&i| rows[i].value(&x) > 0.0).count();
        assert_eq!(on, 3);
        assert!(hinges.iter().all(|&i| rows[i].value(&x).abs() > 1e-3));
    }
}
