//! Log-MPPI (Mohamed, Yin, Liu, RA-L 2022) and plain MPPI on a LiDAR costmap, with the
//! settings of the authors' simulation config.
//!
//! Each control cycle samples K control perturbations over a T-step horizon, rolls the
//! unicycle out under each, and averages the perturbations weighted by exp(−cost/λ):
//! - horizon 6 s at 50 Hz (T = 300), K = 2496 samples, sample 0 noise-free;
//! - noise: plain MPPI draws δu = σ ⊙ N(0, 1) (σ = [0.152, 0.166], λ = 0.572); log-MPPI draws
//!   the normal–log-normal mixture δu = σ ⊙ LN ⊙ N(0, 1) (σ = [0.045, 0.047], λ = 0.169,
//!   LN = exp(N(μ, s²)) with (μ, s) from the original's `Normal2LogN(0, mean σ)`);
//! - running cost per step: Σ wᵢ(sᵢ − targetᵢ)² with w = [2.5, 2.5] on x and y (the original's
//!   yaw term, weight 2, only acts within 0.4 m of a goal heading, which these tasks lack), +1e7 when any of four
//!   points at ±0.22 m along the body axes lies on a costmap cell with cost > 0, and the
//!   information-theoretic control cost ½(1 − 1/ν)·R·δu² + R·δu·u + ½R·u² with R = λ/σ and
//!   exploration variance ν = 1200; clamped to [−1e8, 1e10] and multiplied by dt;
//! - update U ← U + Σ w_k δu_k / Σ w_k, then a Savitzky–Golay filter (window 51, order 3).
//!
//! The original runs at 50 Hz and shifts its control sequence by one step per cycle. Here the
//! planner is called at the simulator's control rate (20 Hz), so the sequence is shifted by
//! the time elapsed since the last call (2.5 steps, by linear interpolation), padding the end
//! with zeros as the original's zero policy does. The rollout clamps controls to the
//! experiment's limits (1.0 m/s, 1.57 rad/s) rather than the original's 0.6 × (2.0, 1.5).
//!
//! Rollouts run in parallel over samples; every buffer is allocated once, so the inner loop
//! allocates nothing. Each sample's noise comes from its own generator seeded by (seed,
//! cycle, sample), so results do not depend on the thread count.

use crate::costmap::{Costmap, CostmapConfig};
use crate::savgol::SavGol;
use crate::{LocalPlanner, Observation};
use lflh_core::rng::{Rng, derive_seed};
use lflh_core::{Pose2, Twist, Vec2};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How perturbations are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NoiseKind {
    /// Normal–log-normal mixture (log-MPPI).
    LogNormal,
    /// Gaussian (plain MPPI).
    Gaussian,
}

/// Parameters of one noise model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    /// Per-channel scale σ of (v, ω).
    pub std: [f64; 2],
    /// Temperature λ.
    pub lambda: f64,
}

/// MPPI parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MppiConfig {
    /// Which noise `log-mppi` uses (`mppi` always uses Gaussian).
    pub noise: NoiseKind,
    /// Log-normal mixture parameters.
    pub log_normal: NoiseConfig,
    /// Gaussian parameters.
    pub gaussian: NoiseConfig,
    /// Horizon (s).
    pub horizon: f64,
    /// Rollout rate (Hz).
    pub rate_hz: f64,
    /// Number of sampled rollouts.
    pub samples: usize,
    /// Exploration variance ν.
    pub exploration_variance: f64,
    /// State-cost weights of x and y. (The original's yaw weight, 2, only acts within 0.4 m
    /// of a goal with a desired heading; these tasks have neither, so it is left out.)
    pub weights: [f64; 2],
    /// Cost of a step in collision.
    pub collision_cost: f64,
    /// Collision probe points lie this far along ±body x and ±body y (m).
    pub collision_offset: f64,
    /// Speed limits (m/s): the rollout clamps v to [v_min, v_max].
    pub v_min: f64,
    /// Upper speed limit (m/s).
    pub v_max: f64,
    /// Yaw-rate limit (rad/s).
    pub omega_max: f64,
    /// Savitzky–Golay window (odd; 0 disables smoothing).
    pub savgol_window: usize,
    /// Savitzky–Golay polynomial order.
    pub savgol_order: usize,
    /// Seed of the perturbations.
    pub seed: u64,
    /// The costmap (the original's: 12 × 12 m at 0.05 m, inflation 0.23 m).
    pub costmap: CostmapConfig,
}

impl MppiConfig {
    /// Checks the values (`planners.mppi` in messages): v_min ≤ v_max, positive limits,
    /// temperatures and steps, a Savitzky–Golay window that fits its order, and at most
    /// 100,000 samples and 10,000 horizon steps.
    pub fn validate(&self) -> Result<(), String> {
        use crate::{check_count as n, check_range as r};
        n("planners.mppi.samples", self.samples, 1, 100_000)?;
        r("planners.mppi.horizon", self.horizon, 1e-3, 60.0)?;
        r("planners.mppi.rate_hz", self.rate_hz, 1e-3, 1e3)?;
        if self.horizon * self.rate_hz > 10_000.0 {
            return Err(format!(
                "planners.mppi: horizon × rate_hz gives {:.0} steps (at most 10000)",
                self.horizon * self.rate_hz
            ));
        }
        r("planners.mppi.v_max", self.v_max, -100.0, 100.0)?;
        r("planners.mppi.v_min", self.v_min, -100.0, 100.0)?;
        if self.v_min > self.v_max {
            return Err(format!(
                "planners.mppi.v_min ({}) must not exceed v_max ({})",
                self.v_min, self.v_max
            ));
        }
        r("planners.mppi.omega_max", self.omega_max, 1e-6, 100.0)?;
        r(
            "planners.mppi.exploration_variance",
            self.exploration_variance,
            1e-9,
            1e12,
        )?;
        for (k, c) in [
            ("log_normal", &self.log_normal),
            ("gaussian", &self.gaussian),
        ] {
            for (i, s) in c.std.iter().enumerate() {
                r(&format!("planners.mppi.{k}.std[{i}]"), *s, 0.0, 100.0)?;
            }
            r(&format!("planners.mppi.{k}.lambda"), c.lambda, 1e-9, 1e9)?;
        }
        for (i, w) in self.weights.iter().enumerate() {
            r(&format!("planners.mppi.weights[{i}]"), *w, 0.0, 1e9)?;
        }
        r(
            "planners.mppi.collision_cost",
            self.collision_cost,
            0.0,
            1e15,
        )?;
        r(
            "planners.mppi.collision_offset",
            self.collision_offset,
            0.0,
            10.0,
        )?;
        if self.savgol_window != 0
            && (self.savgol_window.is_multiple_of(2) || self.savgol_window <= self.savgol_order)
        {
            return Err(
                "planners.mppi.savgol_window must be 0 (off) or odd and larger than savgol_order"
                    .into(),
            );
        }
        self.costmap.validate("planners.mppi.costmap")
    }
}

impl Default for MppiConfig {
    fn default() -> Self {
        MppiConfig {
            noise: NoiseKind::LogNormal,
            log_normal: NoiseConfig {
                std: [0.045, 0.047],
                lambda: 0.169,
            },
            gaussian: NoiseConfig {
                std: [0.152, 0.166],
                lambda: 0.572,
            },
            horizon: 6.0,
            rate_hz: 50.0,
            samples: 2496,
            exploration_variance: 1200.0,
            weights: [2.5, 2.5],
            collision_cost: 1e7,
            collision_offset: 0.22,
            v_min: -1.0,
            v_max: 1.0,
            omega_max: 1.57,
            savgol_window: 51,
            savgol_order: 3,
            seed: 0,
            costmap: CostmapConfig {
                size: 12.0,
                inflation_radius: 0.23,
                ..CostmapConfig::default()
            },
        }
    }
}

/// (μ, s) of the normal underlying the log-normal factor, from the original's
/// `Normal2LogN(0, m)` with m the mean of σ: μ = exp(m/2), s² = eᵐ(eᵐ − 1).
pub fn log_normal_params(std: [f64; 2]) -> (f64, f64) {
    let m = 0.5 * (std[0] + std[1]);
    (m.exp().sqrt(), (m.exp() * (m.exp() - 1.0)).sqrt())
}

/// Normalised importance weights exp(−(S − min S)/λ) / Σ.
pub fn importance_weights(costs: &[f64], lambda: f64, out: &mut Vec<f64>) {
    let min = costs.iter().copied().fold(f64::INFINITY, f64::min);
    out.clear();
    out.extend(costs.iter().map(|&s| (-(s - min) / lambda).exp()));
    let sum: f64 = out.iter().sum();
    for w in out.iter_mut() {
        *w /= sum;
    }
}

/// The MPPI local planner.
pub struct MppiPlanner {
    cfg: MppiConfig,
    kind: NoiseKind,
    name: &'static str,
    costmap: Costmap,
    steps: usize,
    dt: f64,
    /// Nominal control sequence, (v, ω) per step.
    u: Vec<[f64; 2]>,
    /// Perturbations, sample-major: K × T × 2.
    du: Vec<f32>,
    costs: Vec<f64>,
    weights: Vec<f64>,
    savgol: Option<SavGol>,
    cycle: u64,
    last_time: Option<f64>,
    scratch: Vec<f64>,
    scratch2: Vec<f64>,
}

impl MppiPlanner {
    /// Log-MPPI (`log-mppi`) with the configured noise, or plain MPPI (`mppi`, Gaussian).
    pub fn new(cfg: MppiConfig, log: bool) -> Self {
        let steps = (cfg.horizon * cfg.rate_hz).round().max(1.0) as usize;
        let kind = if log { cfg.noise } else { NoiseKind::Gaussian };
        let savgol = (cfg.savgol_window > cfg.savgol_order && cfg.savgol_window % 2 == 1)
            .then(|| SavGol::new(cfg.savgol_window, cfg.savgol_order));
        MppiPlanner {
            costmap: Costmap::new(cfg.costmap.clone()),
            kind,
            name: if log { "log-mppi" } else { "mppi" },
            steps,
            dt: 1.0 / cfg.rate_hz,
            u: vec![[0.0; 2]; steps],
            du: vec![0.0; cfg.samples * steps * 2],
            costs: vec![0.0; cfg.samples],
            weights: Vec::with_capacity(cfg.samples),
            savgol,
            cycle: 0,
            last_time: None,
            scratch: vec![0.0; steps],
            scratch2: vec![0.0; steps],
            cfg,
        }
    }

    /// The costmap as of the last cycle.
    pub fn costmap(&self) -> &Costmap {
        &self.costmap
    }

    /// The nominal control sequence.
    pub fn nominal(&self) -> &[[f64; 2]] {
        &self.u
    }

    /// Rollout steps per cycle (samples × horizon steps).
    pub fn rollout_steps(&self) -> usize {
        self.cfg.samples * self.steps
    }

    fn noise(&self) -> &NoiseConfig {
        match self.kind {
            NoiseKind::LogNormal => &self.cfg.log_normal,
            NoiseKind::Gaussian => &self.cfg.gaussian,
        }
    }

    /// Shifts the nominal sequence forward by `shift` steps (fractional: linear
    /// interpolation), with zeros beyond its end.
    fn shift(&mut self, shift: f64) {
        if shift <= 0.0 {
            return;
        }
        let t = self.steps;
        let old = self.u.clone();
        let at = |f: f64, c: usize| -> f64 {
            let i = f.floor() as usize;
            let a = f - i as f64;
            let g = |k: usize| if k < t { old[k][c] } else { 0.0 };
            g(i) * (1.0 - a) + g(i + 1) * a
        };
        for i in 0..t {
            let f = i as f64 + shift;
            self.u[i] = [at(f, 0), at(f, 1)];
        }
    }

    /// One optimisation from `pose` towards `goal` on the current costmap; returns the
    /// command (the first control of the updated sequence).
    pub fn optimise(&mut self, pose: Pose2, goal: Vec2) -> Twist {
        let cfg = &self.cfg;
        let noise = self.noise().clone();
        let (steps, dt, kind) = (self.steps, self.dt, self.kind);
        let (ln_mu, ln_s) = log_normal_params(noise.std);
        let r = [noise.lambda / noise.std[0], noise.lambda / noise.std[1]];
        let inv_nu = 1.0 / cfg.exploration_variance;
        let seed = derive_seed(cfg.seed, &[self.cycle]);
        let u = &self.u;
        let map = &self.costmap;
        let n = map.size_cells();
        let res = map.resolution();
        let origin = map.origin();
        let grid = map.costs();
        // Cost > 0 at a probe point is a collision; outside the window counts as free.
        let hit = |x: f64, y: f64| -> bool {
            let fx = (x - origin.x) / res;
            let fy = (y - origin.y) / res;
            if fx < 0.0 || fy < 0.0 {
                return false;
            }
            let (cx, cy) = (fx as usize, fy as usize);
            cx < n && cy < n && grid[cy * n + cx] > 0
        };
        let off = cfg.collision_offset;
        let (w, coll) = (cfg.weights, cfg.collision_cost);
        let (vmin, vmax, wmax) = (cfg.v_min, cfg.v_max, cfg.omega_max);
        self.du
            .par_chunks_mut(steps * 2)
            .zip(self.costs.par_iter_mut())
            .enumerate()
            .for_each(|(k, (du, cost))| {
                let mut rng = Rng::seed_from_u64(derive_seed(seed, &[k as u64]));
                let (mut x, mut y) = (pose.x, pose.y);
                let (mut c, mut s) = (pose.yaw.cos(), pose.yaw.sin());
                let mut total = 0.0;
                for t in 0..steps {
                    let (e0, e1) = if k == 0 {
                        (0.0, 0.0)
                    } else {
                        let z0: f64 = StandardNormal.sample(&mut rng);
                        let z1: f64 = StandardNormal.sample(&mut rng);
                        match kind {
                            NoiseKind::Gaussian => (noise.std[0] * z0, noise.std[1] * z1),
                            NoiseKind::LogNormal => {
                                let l0: f64 = StandardNormal.sample(&mut rng);
                                let l1: f64 = StandardNormal.sample(&mut rng);
                                (
                                    noise.std[0] * (ln_mu + ln_s * l0).exp() * z0,
                                    noise.std[1] * (ln_mu + ln_s * l1).exp() * z1,
                                )
                            }
                        }
                    };
                    du[2 * t] = e0 as f32;
                    du[2 * t + 1] = e1 as f32;
                    let (e0, e1) = (du[2 * t] as f64, du[2 * t + 1] as f64);
                    let [u0, u1] = u[t];
                    let v = (u0 + e0).clamp(vmin, vmax);
                    let om = (u1 + e1).clamp(-wmax, wmax);
                    // Euler step of the unicycle; the heading's cosine and sine are rotated
                    // by a series expansion (|ω·dt| ≤ 0.03 rad: error below 1e-12).
                    x += v * c * dt;
                    y += v * s * dt;
                    let a = om * dt;
                    let a2 = a * a;
                    let (ca, sa) = (
                        1.0 - a2 * (0.5 - a2 / 24.0),
                        a * (1.0 - a2 * (1.0 / 6.0 - a2 / 120.0)),
                    );
                    (c, s) = (c * ca - s * sa, s * ca + c * sa);
                    let (dx, dy) = (x - goal.x, y - goal.y);
                    let mut q = w[0] * dx * dx + w[1] * dy * dy;
                    if hit(x + off * c, y + off * s)
                        || hit(x - off * c, y - off * s)
                        || hit(x - off * s, y + off * c)
                        || hit(x + off * s, y - off * c)
                    {
                        q += coll;
                    }
                    q += 0.5 * (1.0 - inv_nu) * (r[0] * e0 * e0 + r[1] * e1 * e1)
                        + (r[0] * e0 * u0 + r[1] * e1 * u1)
                        + 0.5 * (r[0] * u0 * u0 + r[1] * u1 * u1);
                    total += q.clamp(-1e8, 1e10) * dt;
                }
                *cost = total;
            });
        importance_weights(&self.costs, noise.lambda, &mut self.weights);
        // Weighted average of the perturbations: partial sums over fixed blocks of samples,
        // added in block order, so the result does not depend on how work was split.
        const BLOCK: usize = 64;
        let weights = &self.weights;
        let partials: Vec<Vec<f64>> = self
            .du
            .par_chunks(BLOCK * steps * 2)
            .zip(weights.par_chunks(BLOCK))
            .map(|(du, w)| {
                let mut acc = vec![0.0f64; steps * 2];
                for (d, &wk) in du.chunks(steps * 2).zip(w) {
                    if wk > 0.0 {
                        for (a, x) in acc.iter_mut().zip(d) {
                            *a += wk * *x as f64;
                        }
                    }
                }
                acc
            })
            .collect();
        let mut delta = vec![0.0f64; steps * 2];
        for p in &partials {
            for (d, x) in delta.iter_mut().zip(p) {
                *d += x;
            }
        }
        for t in 0..steps {
            self.u[t][0] += delta[2 * t];
            self.u[t][1] += delta[2 * t + 1];
        }
        if let Some(sg) = &self.savgol {
            for ch in 0..2 {
                for t in 0..steps {
                    self.scratch[t] = self.u[t][ch];
                }
                sg.apply(&self.scratch, &mut self.scratch2);
                for t in 0..steps {
                    self.u[t][ch] = self.scratch2[t];
                }
            }
        }
        self.cycle += 1;
        let [v, om] = self.u[0];
        Twist::new(
            v.clamp(self.cfg.v_min, self.cfg.v_max),
            om.clamp(-self.cfg.omega_max, self.cfg.omega_max),
        )
    }
}

impl LocalPlanner for MppiPlanner {
    fn name(&self) -> &str {
        self.name
    }

    fn reset(&mut self) {
        self.u.fill([0.0; 2]);
        self.costmap.reset();
        self.cycle = 0;
        self.last_time = None;
    }

    fn plan(&mut self, obs: &Observation) -> Twist {
        self.costmap.update_from(obs);
        if let Some(t0) = self.last_time {
            self.shift((obs.time - t0) / self.dt);
        }
        self.last_time = Some(obs.time);
        self.optimise(obs.odom.pose, obs.goal)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_normal_parameters_match_the_original() {
        let (mu, s) = log_normal_params([0.045, 0.047]);
        assert!(
            (mu - 1.0233).abs() < 1e-4 && (s - 0.2220).abs() < 1e-4,
            "{mu} {s}"
        );
        // The resulting perturbation's standard deviation, E[(σ·LN·Z)²] = σ²·exp(2μ + 2s²).
        let sd = 0.045 * (2.0 * mu + 2.0 * s * s).exp().sqrt();
        assert!((sd - 0.1315).abs() < 5e-4, "{sd}");
    }

    #[test]
    fn weights_favour_low_cost_and_sum_to_one() {
        let mut w = Vec::new();
        importance_weights(&[10.0, 11.0, 10.0 + 0.169 * 3.0], 0.169, &mut w);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        // exp(−Δ/λ) ratios.
        assert!((w[2] / w[0] - (-3.0f64).exp()).abs() < 1e-12);
        assert!(w[1] < 1e-2 * w[0]);
        // Huge costs (collisions) must not overflow.
        importance_weights(&[1e9, 1e9 + 1.0], 0.1, &mut w);
        assert!(w.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn fractional_shift_interpolates_and_pads_with_zero() {
        let mut p = MppiPlanner::new(
            MppiConfig {
                samples: 4,
                horizon: 0.1,
                ..Default::default()
            },
            true,
        );
        p.u = (0..5).map(|i| [i as f64, -(i as f64)]).collect();
        p.shift(2.5);
        assert_eq!(p.u[0], [2.5, -2.5]);
        assert_eq!(p.u[1], [3.5, -3.5]);
        assert_eq!(p.u[2], [2.0, -2.0]);
        assert_eq!(p.u[3], [0.0, 0.0]);
    }
}
