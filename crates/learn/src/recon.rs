//! The reconstruction loss of the hallucination model: how far the decoder's re-planned
//! trajectory is from the recorded one, and its gradient with respect to the control points.
//!
//! The re-planned trajectory is the cubic B-spline of the control points C at the 106 label
//! times: positions p̂ = B·C, velocities ṗ = B′·C and accelerations p̈ = B″·C. Its forward
//! speed is v̂ = ‖ṗ‖ and its yaw rate ω̂ = (ṗ × p̈)/‖ṗ‖² (the denominator floored at
//! (0.05 m/s)² so that a standing robot has a finite yaw rate). With the recorded positions
//! p and body-frame (v, ω),
//!
//! L = ½ Σₜ [ w_p‖p̂ₜ − pₜ‖² + w_v(v̂ₜ − vₜ)² + w_ω(ω̂ₜ − ωₜ)² ]
//!
//! which is LfLH's "sum over time, mean over the two axes" with (x, y, v, ω) in place of
//! (x, y, vₓ, v_y). The gradient is in closed form.

use lflh_core::Vec2;
use lflh_core::plan::{NUM_CONTROL_POINTS, SplineBasis};
use serde::{Deserialize, Serialize};

/// Weights of the reconstruction terms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReconWeights {
    /// Position error weight.
    pub position: f64,
    /// Speed error weight.
    pub speed: f64,
    /// Yaw-rate error weight.
    pub yaw_rate: f64,
}

impl Default for ReconWeights {
    fn default() -> Self {
        ReconWeights {
            position: 1.0,
            speed: 1.0,
            yaw_rate: 1.0,
        }
    }
}

/// Speed below which the yaw rate's denominator is floored (m/s).
const V_FLOOR: f64 = 0.05;

/// The recorded target of one window at the label times.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    /// Positions (body frame at t = 0).
    pub pos: Vec<Vec2>,
    /// Forward speeds.
    pub v: Vec<f64>,
    /// Yaw rates.
    pub omega: Vec<f64>,
}

/// Reconstruction loss terms of one window.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReconLoss {
    /// The weighted total L.
    pub total: f64,
    /// ½Σ‖p̂ − p‖² (unweighted).
    pub position: f64,
    /// ½Σ(v̂ − v)².
    pub speed: f64,
    /// ½Σ(ω̂ − ω)².
    pub yaw_rate: f64,
    /// Largest position error (m).
    pub max_position_error: f64,
}

/// The loss of control points `c` against `target`, and ∂L/∂C (one row per control point).
pub fn loss_and_grad(
    basis: &SplineBasis,
    c: &[[f64; 2]],
    target: &Target,
    w: &ReconWeights,
) -> (ReconLoss, Vec<[f64; 2]>) {
    let k = NUM_CONTROL_POINTS;
    assert_eq!(c.len(), k);
    let n = basis.times.len();
    let mut grad = vec![[0.0; 2]; k];
    let mut out = ReconLoss::default();
    let apply = |m: &lflh_core::plan::Matrix, r: usize| -> [f64; 2] {
        let row = m.row(r);
        let mut s = [0.0; 2];
        for j in 0..k {
            s[0] += row[j] * c[j][0];
            s[1] += row[j] * c[j][1];
        }
        s
    };
    let add = |m: &lflh_core::plan::Matrix, r: usize, g: [f64; 2], grad: &mut Vec<[f64; 2]>| {
        let row = m.row(r);
        for j in 0..k {
            grad[j][0] += row[j] * g[0];
            grad[j][1] += row[j] * g[1];
        }
    };
    for t in 0..n {
        let p = apply(&basis.value, t);
        let v = apply(&basis.d1, t);
        let a = apply(&basis.d2, t);
        let e = [p[0] - target.pos[t].x, p[1] - target.pos[t].y];
        out.position += 0.5 * (e[0] * e[0] + e[1] * e[1]);
        out.max_position_error = out.max_position_error.max(e[0].hypot(e[1]));
        add(
            &basis.value,
            t,
            [w.position * e[0], w.position * e[1]],
            &mut grad,
        );

        let speed = v[0].hypot(v[1]);
        let ev = speed - target.v[t];
        out.speed += 0.5 * ev * ev;
        if speed > 0.0 {
            add(
                &basis.d1,
                t,
                [w.speed * ev * v[0] / speed, w.speed * ev * v[1] / speed],
                &mut grad,
            );
        }

        let n2 = v[0] * v[0] + v[1] * v[1];
        let den = n2.max(V_FLOOR * V_FLOOR);
        let cross = v[0] * a[1] - v[1] * a[0];
        let om = cross / den;
        let eo = om - target.omega[t];
        out.yaw_rate += 0.5 * eo * eo;
        // ∂ω̂/∂ṗ and ∂ω̂/∂p̈; the floor makes the denominator constant below V_FLOOR.
        let mut dv = [a[1] / den, -a[0] / den];
        if n2 > V_FLOOR * V_FLOOR {
            dv[0] -= cross * 2.0 * v[0] / (den * den);
            dv[1] -= cross * 2.0 * v[1] / (den * den);
        }
        let da = [-v[1] / den, v[0] / den];
        let s = w.yaw_rate * eo;
        add(&basis.d1, t, [s * dv[0], s * dv[1]], &mut grad);
        add(&basis.d2, t, [s * da[0], s * da[1]], &mut grad);
    }
    out.total = w.position * out.position + w.speed * out.speed + w.yaw_rate * out.yaw_rate;
    (out, grad)
}

#[cfg(test)]
mod tests {
    use super::*;
    use lflh_core::rng::rng_for;
    use rand::RngExt;

    #[test]
    fn gradient_matches_finite_differences() {
        let basis = SplineBasis::label();
        let mut rng = rng_for(1, &[]);
        let w = ReconWeights {
            position: 1.0,
            speed: 0.7,
            yaw_rate: 1.3,
        };
        for _ in 0..5 {
            let c: Vec<[f64; 2]> = (0..17)
                .map(|j| {
                    [
                        0.15 * j as f64 * 0.9 + rng.random_range(-0.05..0.05),
                        rng.random_range(-0.1..0.1),
                    ]
                })
                .collect();
            let target = Target {
                pos: (0..106)
                    .map(|t| Vec2::new(t as f64 * 0.02 * 0.85, 0.01 * t as f64 * 0.02))
                    .collect(),
                v: (0..106).map(|_| rng.random_range(0.6..1.0)).collect(),
                omega: (0..106).map(|_| rng.random_range(-0.5..0.5)).collect(),
            };
            let (l, g) = loss_and_grad(&basis, &c, &target, &w);
            for j in 0..17 {
                for a in 0..2 {
                    let h = 1e-6;
                    let mut cp = c.clone();
                    cp[j][a] += h;
                    let mut cm = c.clone();
                    cm[j][a] -= h;
                    let fd = (loss_and_grad(&basis, &cp, &target, &w).0.total
                        - loss_and_grad(&basis, &cm, &target, &w).0.total)
                        / (2.0 * h);
                    assert!(
                        (fd - g[j][a]).abs() < 1e-5 * (1.0 + fd.abs()),
                        "C[{j}][{a}]: {} vs {fd}",
                        g[j][a]
                    );
                }
            }
            assert!(l.total > 0.0);
        }
    }

    #[test]
    fn a_straight_constant_speed_plan_reconstructs_exactly() {
        // Control points on a line at spacing 0.15·v reproduce x = v·t, speed v, no turning.
        let basis = SplineBasis::label();
        let v = 0.8;
        let c: Vec<[f64; 2]> = (0..17)
            .map(|j| [v * (j as f64 - 1.0) * 0.15, 0.0])
            .collect();
        let target = Target {
            pos: basis.times.iter().map(|&t| Vec2::new(v * t, 0.0)).collect(),
            v: vec![v; basis.times.len()],
            omega: vec![0.0; basis.times.len()],
        };
        let (l, _) = loss_and_grad(&basis, &c, &target, &ReconWeights::default());
        assert!(l.total < 1e-20, "{l:?}");
    }
}
