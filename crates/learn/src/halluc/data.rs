//! Plan windows prepared for the hallucination model: encoder input, reference points,
//! reconstruction target and location-prior statistics.

use crate::decoder::{Obstacle, Shape};
use crate::halluc::model::{Kind, PARAMS};
use crate::recon::Target;
use lflh_core::plan::{NUM_CONTROL_POINTS, Window, reference_time};

/// One window, ready for the model.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// Index of the window's t = 0 sample in the recording.
    pub index: usize,
    /// Encoder input, 4 × 121 row-major.
    pub input: Vec<f64>,
    /// Reference points r₀…r₁₆ (body frame at t = 0).
    pub refs: [[f64; 2]; NUM_CONTROL_POINTS],
    /// Reconstruction target at the label times.
    pub target: Target,
    /// Location prior mean: the plan's mean position over the window.
    pub prior_mean: [f64; 2],
    /// Location prior variance per axis: 2·max(var, floor).
    pub prior_var: [f64; 2],
}

impl Prepared {
    /// Prepares `w`; `var_floor` is LfLH's minimum variance of the location prior.
    pub fn new(w: &Window, var_floor: f64) -> Self {
        let refs = w.reference_points().map(|p| [p.x, p.y]);
        let target = Target {
            pos: w.label_pos().to_vec(),
            v: w.label_twist().iter().map(|t| t.v).collect(),
            omega: w.label_twist().iter().map(|t| t.omega).collect(),
        };
        let n = w.pos.len() as f64;
        let mut mean = [0.0; 2];
        for p in &w.pos {
            mean[0] += p.x / n;
            mean[1] += p.y / n;
        }
        // Unbiased variance, as torch.var.
        let mut var = [0.0; 2];
        for p in &w.pos {
            var[0] += (p.x - mean[0]).powi(2) / (n - 1.0);
            var[1] += (p.y - mean[1]).powi(2) / (n - 1.0);
        }
        Prepared {
            index: w.index,
            input: w.encoder_input(),
            refs,
            target,
            prior_mean: mean,
            prior_var: [2.0 * var[0].max(var_floor), 2.0 * var[1].max(var_floor)],
        }
    }
}

/// Decoder obstacles from model parameters (one row of four per obstacle).
pub fn obstacles(kind: Kind, radius: f64, params: &[[f64; PARAMS]]) -> Vec<Obstacle> {
    params
        .iter()
        .map(|p| match kind {
            Kind::Dynamic => Obstacle {
                p0: [p[0], p[1]],
                v: [p[2], p[3]],
                shape: Shape::Circle(radius),
            },
            Kind::Static => Obstacle {
                p0: [p[0], p[1]],
                v: [0.0, 0.0],
                shape: Shape::Ellipse([p[2], p[3]]),
            },
        })
        .collect()
}

/// Obstacle centre at time `t` (s since the window's t = 0).
pub fn centre_at(o: &Obstacle, t: f64) -> [f64; 2] {
    [o.p0[0] + o.v[0] * t, o.p0[1] + o.v[1] * t]
}

/// Smallest distance between an obstacle's surface and the robot at the same instant, over
/// the given (time, position) pairs. For ellipses the surface distance is measured along the
/// ray from the centre (the radius-along-direction of the decoder).
pub fn surface_clearance(o: &Obstacle, path: impl Iterator<Item = (f64, [f64; 2])>) -> f64 {
    path.map(|(t, p)| {
        let c = centre_at(o, t);
        let d = [p[0] - c[0], p[1] - c[1]];
        let n = d[0].hypot(d[1]);
        let rho = match o.shape {
            Shape::Circle(r) => r,
            Shape::Ellipse([a, b]) => {
                if n < 1e-9 {
                    a.max(b)
                } else {
                    1.0 / ((d[0] / n / a).powi(2) + (d[1] / n / b).powi(2)).sqrt()
                }
            }
        };
        n - rho
    })
    .fold(f64::INFINITY, f64::min)
}

/// The reference points with their times, for [`surface_clearance`].
pub fn reference_path(p: &Prepared) -> impl Iterator<Item = (f64, [f64; 2])> + '_ {
    p.refs
        .iter()
        .enumerate()
        .map(|(j, r)| (reference_time(j), *r))
}

/// The recorded label positions with their times (106 samples over 0 … 2.1 s).
pub fn label_path(p: &Prepared) -> impl Iterator<Item = (f64, [f64; 2])> + '_ {
    p.target
        .pos
        .iter()
        .enumerate()
        .map(|(k, q)| (k as f64 * 0.02, [q.x, q.y]))
}
