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
//! Rollouts run in parallel over blocks of sixteen samples, in f32 lanes relative to the
//! robot's pose (the kernel vectorises; on x86-64 it is also compiled for AVX2 and AVX-512,
//! picked at run time, with bit-identical results), with the costs summed in f64. The noise is counter-based: the
//! normals of sample k at step t are a fixed function of (seed, cycle, k, t) (Box–Muller on
//! two rounds of a 32-bit mixer, [`crate::fastmath`]), so results depend neither on the
//! thread count nor on the order of work. Every buffer is allocated once: a control cycle
//! allocates nothing.

use crate::costmap::{Costmap, CostmapConfig};
use crate::fastmath;
use crate::savgol::SavGol;
use crate::{LocalPlanner, Observation};
use lflh_core::rng::derive_seed;
use lflh_core::{Pose2, Twist, Vec2};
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
    pub fn validate(&self) -> Result<(), crate::InvalidSetting> {
        use crate::{check_count as n, check_range as r};
        n("planners.mppi.samples", self.samples, 1, 100_000)?;
        r("planners.mppi.horizon", self.horizon, 1e-3, 60.0)?;
        r("planners.mppi.rate_hz", self.rate_hz, 1e-3, 1e3)?;
        if self.horizon * self.rate_hz > 10_000.0 {
            return Err(format!(
                "planners.mppi: horizon × rate_hz gives {:.0} steps (at most 10000)",
                self.horizon * self.rate_hz
            )
            .into());
        }
        r("planners.mppi.v_max", self.v_max, -100.0, 100.0)?;
        r("planners.mppi.v_min", self.v_min, -100.0, 100.0)?;
        if self.v_min > self.v_max {
            return Err(format!(
                "planners.mppi.v_min ({}) must not exceed v_max ({})",
                self.v_min, self.v_max
            )
            .into());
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

/// Samples per lane block of the rollout kernel (one AVX-512 register of f32, two of AVX2).
const LANES: usize = 16;
/// Lane blocks per partial sum of the weighted average (64 samples).
const GROUP: usize = 4;

/// Everything one cycle's rollouts read, in f32 and relative to the robot's pose (so that
/// positions stay small and f32 keeps them to micrometres).
struct Kernel<'a> {
    dt: f32,
    dt64: f64,
    std: [f32; 2],
    ln_mu: f32,
    ln_s: f32,
    r: [f32; 2],
    /// ½(1 − 1/ν).
    half_explore: f32,
    w: [f32; 2],
    coll: f32,
    v_lim: [f32; 2],
    w_max: f32,
    /// Goal minus pose (m).
    goal: [f32; 2],
    /// The pose's heading.
    heading: [f32; 2],
    /// The pose in cell coordinates of the costmap.
    cell0: [f32; 2],
    inv_res: f32,
    /// Probe offset in cells.
    off_cells: f32,
    n: usize,
    /// The costmap's cells with one extra free cell at the end, where probes outside the map
    /// look (so the lookup needs no branch).
    grid: &'a [u8],
    /// Per step of the horizon: nominal (v, ω) and ½(R₀u₀² + R₁u₁²).
    nominal: &'a [[f32; 3]],
    seed: u64,
    avx2: bool,
    avx512: bool,
}

impl Kernel<'_> {
    /// Rolls out lane block `b` (samples b·LANES …): writes its perturbations (layout
    /// `[t][channel][lane]`) and costs.
    fn run(&self, b: usize, log: bool, du: &mut [f32], cost: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if self.avx512 {
            // SAFETY: `avx512` is set only when the CPU reports AVX-512F (`MppiPlanner::new`).
            unsafe { self.run_avx512(b, log, du, cost) };
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only when the CPU reports AVX2 (`MppiPlanner::new`).
            unsafe { self.run_avx2(b, log, du, cost) };
            return;
        }
        self.run_any(b, log, du, cost);
    }

    /// [`Kernel::run_any`] compiled with AVX2 enabled: identical results (no FMA contraction,
    /// no libm), twice the lanes per instruction.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn run_avx2(&self, b: usize, log: bool, du: &mut [f32], cost: &mut [f64]) {
        self.run_any(b, log, du, cost)
    }

    /// [`Kernel::run_any`] compiled with AVX-512F enabled.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn run_avx512(&self, b: usize, log: bool, du: &mut [f32], cost: &mut [f64]) {
        self.run_any(b, log, du, cost)
    }

    /// The kernel for either noise; inlined into each build above, so each compiles it for
    /// its own instruction set.
    #[inline(always)]
    fn run_any(&self, b: usize, log: bool, du: &mut [f32], cost: &mut [f64]) {
        if log {
            self.lanes::<true>(b, du, cost)
        } else {
            self.lanes::<false>(b, du, cost)
        }
    }

    #[inline(always)]
    fn lanes<const LOG: bool>(&self, b: usize, du: &mut [f32], cost: &mut [f64]) {
        const L: usize = LANES;
        let mut ka = [0u32; L];
        let mut kb = [0u32; L];
        // Sample 0 is the noise-free nominal sequence.
        let mut on = [1.0f32; L];
        for j in 0..L {
            let k = (b * L + j) as u64;
            (ka[j], kb[j]) = fastmath::stream_key(self.seed, k);
            if k == 0 {
                on[j] = 0.0;
            }
        }
        let (mut x, mut y) = ([0.0f32; L], [0.0f32; L]);
        let (mut c, mut s) = ([self.heading[0]; L], [self.heading[1]; L]);
        let mut total = [0.0f64; L];
        let n = self.n;
        let nf = n as f32;
        // The extra free cell at the end of `grid`.
        let outside = (self.grid.len() - 1) as u32;
        let (vmin, vmax, wmax) = (self.v_lim[0], self.v_lim[1], self.w_max);
        let (r0, r1) = (self.r[0], self.r[1]);
        for (t, nom) in self.nominal.iter().enumerate() {
            let [u0, u1, ctrl_u] = *nom;
            let ctr = 4 * t as u32;
            let mut e0 = [0.0f32; L];
            let mut e1 = [0.0f32; L];
            for j in 0..L {
                let word = |i: u32| fastmath::counter_word(ka[j], kb[j], ctr + i);
                let (z0, z1) = fastmath::normal_pair(word(0), word(1));
                let (g0, g1) = if LOG {
                    let (l0, l1) = fastmath::normal_pair(word(2), word(3));
                    (
                        fastmath::exp(self.ln_mu + self.ln_s * l0),
                        fastmath::exp(self.ln_mu + self.ln_s * l1),
                    )
                } else {
                    (1.0, 1.0)
                };
                e0[j] = self.std[0] * g0 * z0 * on[j];
                e1[j] = self.std[1] * g1 * z1 * on[j];
            }
            let d = &mut du[2 * t * L..2 * (t + 1) * L];
            d[..L].copy_from_slice(&e0);
            d[L..].copy_from_slice(&e1);
            let mut q = [0.0f32; L];
            let (mut px, mut py) = ([0.0f32; L], [0.0f32; L]);
            for j in 0..L {
                let v = clampf(u0 + e0[j], vmin, vmax);
                let om = clampf(u1 + e1[j], -wmax, wmax);
                // Euler step of the unicycle; the heading's cosine and sine are rotated by a
                // series expansion (|ω·dt| ≤ 0.03 rad: error below 1e-9).
                x[j] += v * c[j] * self.dt;
                y[j] += v * s[j] * self.dt;
                let a = om * self.dt;
                let a2 = a * a;
                let ca = 1.0 - a2 * (0.5 - a2 * (1.0 / 24.0));
                let sa = a * (1.0 - a2 * (1.0 / 6.0 - a2 * (1.0 / 120.0)));
                (c[j], s[j]) = (c[j] * ca - s[j] * sa, s[j] * ca + c[j] * sa);
                let (dx, dy) = (x[j] - self.goal[0], y[j] - self.goal[1]);
                // The critics, summed in this order (the order fixes the rounding).
                q[j] = goal_cost(self.w, dx, dy)
                    + exploration_cost(self.half_explore, [r0, r1], [e0[j], e1[j]])
                    + nominal_cross_cost([r0, r1], [e0[j], e1[j]], [u0, u1])
                    + ctrl_u;
                px[j] = self.cell0[0] + x[j] * self.inv_res;
                py[j] = self.cell0[1] + y[j] * self.inv_res;
            }
            // The four probe points at ±offset along the body axes, in cells, as cell
            // indices; a probe outside the map reads the extra free cell. One simple loop per
            // probe, so that each vectorises.
            let mut probe = [[outside; L]; 4];
            for (i, p) in probe.iter_mut().enumerate() {
                let (sx, sy, swap) = [
                    (1.0, 1.0, false),
                    (-1.0, -1.0, false),
                    (-1.0, 1.0, true),
                    (1.0, -1.0, true),
                ][i];
                for j in 0..L {
                    let (oc, os) = (self.off_cells * c[j], self.off_cells * s[j]);
                    let (ox, oy) = if swap { (os, oc) } else { (oc, os) };
                    let fx = px[j] + sx * ox;
                    let fy = py[j] + sy * oy;
                    let inside = fx >= 0.0 && fy >= 0.0 && fx < nf && fy < nf;
                    let (fx, fy) = if inside { (fx, fy) } else { (0.0, 0.0) };
                    // SAFETY: fx, fy are finite and in [0, n) here (NaN fails `inside`), so
                    // the truncation is defined; the checked `as` would be scalarised for its
                    // saturation and NaN handling.
                    let (cx, cy) =
                        unsafe { (fx.to_int_unchecked::<i32>(), fy.to_int_unchecked::<i32>()) };
                    let idx = cy as u32 * n as u32 + cx as u32;
                    p[j] = if inside { idx } else { outside };
                }
            }
            // The lookups are scalar loads (no byte gather); everything around them stays in
            // lanes. `min(outside)` lets the compiler drop the bounds checks.
            let mut occ = [0u8; L];
            for j in 0..L {
                let g = |p: &[u32; L]| self.grid[(p[j] as usize).min(outside as usize)];
                occ[j] = g(&probe[0]) | g(&probe[1]) | g(&probe[2]) | g(&probe[3]);
            }
            for j in 0..L {
                let qj = collision_cost(q[j], occ[j], self.coll);
                total[j] += clampf(qj, -1e8, 1e10) as f64 * self.dt64;
            }
        }
        cost.copy_from_slice(&total);
    }
}

/// Goal critic of one rollout step: w₀·dx² + w₁·dy², the weighted squared distance from the
/// rollout's position to the goal (`weights` of the config).
#[inline(always)]
fn goal_cost(w: [f32; 2], dx: f32, dy: f32) -> f32 {
    w[0] * dx * dx + w[1] * dy * dy
}

/// The exploration part of MPPI's control cost for perturbation ε: ½(1 − 1/ν)·Σ Rₖεₖ²
/// (`half_explore` is ½(1 − 1/ν), ν the `exploration_variance`; Rₖ = λ/σₖ).
#[inline(always)]
fn exploration_cost(half_explore: f32, r: [f32; 2], e: [f32; 2]) -> f32 {
    half_explore * (r[0] * e[0] * e[0] + r[1] * e[1] * e[1])
}

/// The cross term of MPPI's control cost, Σ Rₖ·εₖ·uₖ, between the perturbation ε and the
/// nominal control u (the nominal's own ½Σ Rₖuₖ² is the same for every sample and is added
/// as precomputed).
#[inline(always)]
fn nominal_cross_cost(r: [f32; 2], e: [f32; 2], u: [f32; 2]) -> f32 {
    r[0] * e[0] * u[0] + r[1] * e[1] * u[1]
}

/// Collision critic: the step's cost `q` plus `collision_cost` where any of the four probe
/// points read an occupied costmap cell (`occ` is their bitwise or).
#[inline(always)]
fn collision_cost(q: f32, occ: u8, coll: f32) -> f32 {
    if occ != 0 { q + coll } else { q }
}

/// `x` clamped to `[lo, hi]` by two selects (min/max instructions; no NaN fix-ups, which
/// `f32::clamp`'s semantics need and which stop vectorisation).
#[inline(always)]
fn clampf(x: f32, lo: f32, hi: f32) -> f32 {
    let x = if x < lo { lo } else { x };
    if x > hi { hi } else { x }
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
    /// Perturbations in lane blocks: `[block][t][channel][lane]`.
    du: Vec<f32>,
    /// Costs, padded to whole lane blocks.
    costs: Vec<f64>,
    weights: Vec<f64>,
    savgol: Option<SavGol>,
    cycle: u64,
    last_time: Option<f64>,
    scratch: Vec<f64>,
    scratch2: Vec<f64>,
    /// The kernel's per-step nominal controls.
    nominal32: Vec<[f32; 3]>,
    /// The costmap's cells plus one free cell (see `Kernel::grid`).
    grid: Vec<u8>,
    /// Partial sums of the weighted average, one per group of samples.
    partials: Vec<f64>,
    /// The sequence before a shift.
    u_old: Vec<[f64; 2]>,
    avx2: bool,
    avx512: bool,
}

impl MppiPlanner {
    /// Log-MPPI (`log-mppi`) with the configured noise, or plain MPPI (`mppi`, Gaussian).
    /// Panics with the validation message on a config that [`MppiConfig::validate`] refuses;
    /// [`MppiPlanner::try_new`] returns it instead.
    pub fn new(cfg: MppiConfig, log: bool) -> Self {
        Self::try_new(cfg, log).unwrap_or_else(|e| panic!("invalid MPPI config: {e}"))
    }

    /// [`MppiPlanner::new`], with an invalid config returned as its validation message.
    pub fn try_new(cfg: MppiConfig, log: bool) -> Result<Self, crate::InvalidSetting> {
        cfg.validate()?;
        let steps = (cfg.horizon * cfg.rate_hz).round().max(1.0) as usize;
        let kind = if log { cfg.noise } else { NoiseKind::Gaussian };
        let savgol = (cfg.savgol_window > cfg.savgol_order && cfg.savgol_window % 2 == 1)
            .then(|| SavGol::new(cfg.savgol_window, cfg.savgol_order));
        let blocks = cfg.samples.div_ceil(LANES);
        let groups = blocks.div_ceil(GROUP);
        #[cfg(target_arch = "x86_64")]
        let avx2 = std::arch::is_x86_feature_detected!("avx2");
        #[cfg(target_arch = "x86_64")]
        let avx512 = std::arch::is_x86_feature_detected!("avx512f");
        #[cfg(not(target_arch = "x86_64"))]
        let (avx2, avx512) = (false, false);
        Ok(MppiPlanner {
            costmap: Costmap::new(cfg.costmap.clone()),
            kind,
            name: if log { "log-mppi" } else { "mppi" },
            steps,
            dt: 1.0 / cfg.rate_hz,
            u: vec![[0.0; 2]; steps],
            du: vec![0.0; blocks * LANES * steps * 2],
            costs: vec![0.0; blocks * LANES],
            weights: Vec::with_capacity(blocks * LANES),
            savgol,
            cycle: 0,
            last_time: None,
            scratch: vec![0.0; steps],
            scratch2: vec![0.0; steps],
            nominal32: vec![[0.0; 3]; steps],
            grid: Vec::new(),
            partials: vec![0.0; groups * steps * 2],
            u_old: vec![[0.0; 2]; steps],
            avx2,
            avx512,
            cfg,
        })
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
        self.u_old.copy_from_slice(&self.u);
        let old = &self.u_old;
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

    /// The perturbation of sample `k` at step `t` in the last cycle (channel 0: v, 1: ω).
    pub fn perturbation(&self, k: usize, t: usize, channel: usize) -> f32 {
        let (b, j) = (k / LANES, k % LANES);
        self.du[((b * self.steps + t) * 2 + channel) * LANES + j]
    }

    /// The rollout costs of the last cycle, one per sample.
    pub fn costs(&self) -> &[f64] {
        &self.costs[..self.cfg.samples]
    }

    /// One optimisation from `pose` towards `goal` on the current costmap; returns the
    /// command (the first control of the updated sequence).
    pub fn optimise(&mut self, pose: Pose2, goal: Vec2) -> Twist {
        let noise = self.noise().clone();
        let (steps, kind) = (self.steps, self.kind);
        let k_samples = self.cfg.samples;
        let (ln_mu, ln_s) = log_normal_params(noise.std);
        let r = [noise.lambda / noise.std[0], noise.lambda / noise.std[1]];
        for (n32, u) in self.nominal32.iter_mut().zip(&self.u) {
            *n32 = [
                u[0] as f32,
                u[1] as f32,
                (0.5 * (r[0] * u[0] * u[0] + r[1] * u[1] * u[1])) as f32,
            ];
        }
        let map = &self.costmap;
        let n = map.size_cells();
        self.grid.clear();
        self.grid.extend_from_slice(map.costs());
        self.grid.push(0);
        let res = map.resolution();
        let origin = map.origin();
        let cfg = &self.cfg;
        let kernel = Kernel {
            dt: self.dt as f32,
            dt64: self.dt,
            std: [noise.std[0] as f32, noise.std[1] as f32],
            ln_mu: ln_mu as f32,
            ln_s: ln_s as f32,
            r: [r[0] as f32, r[1] as f32],
            half_explore: (0.5 * (1.0 - 1.0 / cfg.exploration_variance)) as f32,
            w: [cfg.weights[0] as f32, cfg.weights[1] as f32],
            coll: cfg.collision_cost as f32,
            v_lim: [cfg.v_min as f32, cfg.v_max as f32],
            w_max: cfg.omega_max as f32,
            goal: [(goal.x - pose.x) as f32, (goal.y - pose.y) as f32],
            heading: [pose.yaw.cos() as f32, pose.yaw.sin() as f32],
            cell0: [
                ((pose.x - origin.x) / res) as f32,
                ((pose.y - origin.y) / res) as f32,
            ],
            inv_res: (1.0 / res) as f32,
            off_cells: (cfg.collision_offset / res) as f32,
            n,
            grid: &self.grid,
            nominal: &self.nominal32,
            seed: derive_seed(cfg.seed, &[self.cycle]),
            avx2: self.avx2,
            avx512: self.avx512,
        };
        let log = kind == NoiseKind::LogNormal;
        let block_len = steps * 2 * LANES;
        self.du
            .par_chunks_mut(block_len)
            .zip(self.costs.par_chunks_mut(LANES))
            .enumerate()
            .for_each(|(b, (du, cost))| kernel.run(b, log, du, cost));
        importance_weights(&self.costs[..k_samples], noise.lambda, &mut self.weights);
        // Padding lanes of the last block carry no weight.
        self.weights.resize(self.costs.len(), 0.0);
        // Weighted average of the perturbations: partial sums over fixed groups of samples,
        // added in group order, so the result does not depend on how work was split.
        let weights = &self.weights;
        self.partials
            .par_chunks_mut(steps * 2)
            .zip(self.du.par_chunks(GROUP * block_len))
            .zip(weights.par_chunks(GROUP * LANES))
            .for_each(|((acc, du), w)| {
                acc.fill(0.0);
                for (db, wb) in du.chunks(block_len).zip(w.chunks(LANES)) {
                    if wb.iter().all(|&x| x == 0.0) {
                        continue;
                    }
                    for (a, d) in acc.iter_mut().zip(db.chunks(LANES)) {
                        let mut sum = 0.0;
                        for (&wk, &x) in wb.iter().zip(d) {
                            sum += wk * x as f64;
                        }
                        *a += sum;
                    }
                }
            });
        self.scratch.fill(0.0);
        self.scratch2.fill(0.0);
        for p in self.partials.chunks(steps * 2) {
            for t in 0..steps {
                self.scratch[t] += p[2 * t];
                self.scratch2[t] += p[2 * t + 1];
            }
        }
        for t in 0..steps {
            self.u[t][0] += self.scratch[t];
            self.u[t][1] += self.scratch2[t];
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

    /// A planner at `pose` whose costmap holds a wall of lethal cells across the way ahead,
    /// with a nominal sequence that drives into it, after one cycle.
    /// `isa`: 0 the portable build of the kernel, 1 AVX2 at most, 2 the best the CPU has.
    fn cycle_into_a_wall(log: bool, isa: u8) -> (MppiPlanner, Pose2, Vec2) {
        let pose = Pose2::new(1.3, -0.7, 0.4);
        let goal = Vec2::new(5.0, 1.0);
        // Wide noise, so that the rollouts fan out and some pass the wall.
        let cfg = MppiConfig {
            log_normal: NoiseConfig {
                std: [0.3, 0.8],
                lambda: 0.169,
            },
            gaussian: NoiseConfig {
                std: [0.6, 1.0],
                lambda: 0.572,
            },
            ..Default::default()
        };
        let mut p = MppiPlanner::new(cfg, log);
        p.avx2 = p.avx2 && isa >= 1;
        p.avx512 = p.avx512 && isa >= 2;
        p.costmap.centre_on(pose.position());
        let n = p.costmap.size_cells();
        for cy in n / 2 + 4..n / 2 + 16 {
            p.costmap.set_obstacle(n / 2 + 30, cy);
        }
        p.costmap.refresh();
        p.u.fill([0.7, 0.15]);
        p.optimise(pose, goal);
        (p, pose, goal)
    }

    /// Independent truth: the original scalar f64 rollout (the previous implementation's
    /// arithmetic) from the kernel's own perturbations.
    fn reference_costs(p: &MppiPlanner, u: &[[f64; 2]], pose: Pose2, goal: Vec2) -> Vec<f64> {
        let cfg = &p.cfg;
        let noise = p.noise();
        let r = [noise.lambda / noise.std[0], noise.lambda / noise.std[1]];
        let map = &p.costmap;
        let (n, res, origin, grid) = (
            map.size_cells(),
            map.resolution(),
            map.origin(),
            map.costs(),
        );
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
        (0..cfg.samples)
            .map(|k| {
                let (mut x, mut y, mut th) = (pose.x, pose.y, pose.yaw);
                let mut total = 0.0;
                for (t, &[u0, u1]) in u.iter().enumerate() {
                    let e0 = p.perturbation(k, t, 0) as f64;
                    let e1 = p.perturbation(k, t, 1) as f64;
                    let v = (u0 + e0).clamp(cfg.v_min, cfg.v_max);
                    let om = (u1 + e1).clamp(-cfg.omega_max, cfg.omega_max);
                    x += v * th.cos() * p.dt;
                    y += v * th.sin() * p.dt;
                    th += om * p.dt;
                    let (c, s) = (th.cos(), th.sin());
                    let (dx, dy) = (x - goal.x, y - goal.y);
                    let mut q = cfg.weights[0] * dx * dx + cfg.weights[1] * dy * dy;
                    if hit(x + off * c, y + off * s)
                        || hit(x - off * c, y - off * s)
                        || hit(x - off * s, y + off * c)
                        || hit(x + off * s, y - off * c)
                    {
                        q += cfg.collision_cost;
                    }
                    q += 0.5
                        * (1.0 - 1.0 / cfg.exploration_variance)
                        * (r[0] * e0 * e0 + r[1] * e1 * e1)
                        + (r[0] * e0 * u0 + r[1] * e1 * u1)
                        + 0.5 * (r[0] * u0 * u0 + r[1] * u1 * u1);
                    total += q.clamp(-1e8, 1e10) * p.dt;
                }
                total
            })
            .collect()
    }

    #[test]
    fn rollout_costs_match_a_scalar_f64_rollout_of_the_same_noise() {
        for log in [true, false] {
            let (p, pose, goal) = cycle_into_a_wall(log, 2);
            let u = vec![[0.7, 0.15]; p.steps];
            let want = reference_costs(&p, &u, pose, goal);
            let got = p.costs();
            let collided = want.iter().filter(|&&c| c > 1e5).count();
            // The wall must be in play, or the test proves nothing about the probes.
            assert!(
                collided > 100 && collided < p.cfg.samples - 100,
                "log {log}: {collided} collisions"
            );
            // f32 rollouts drift by micrometres: a probe that lands within that of a cell
            // edge may flip, so allow a handful of samples to differ by one collision step.
            let mut off = 0;
            for (k, (&g, &w)) in got.iter().zip(&want).enumerate() {
                let tol = 1e-4 * w.abs().max(1.0);
                if (g - w).abs() > tol {
                    off += 1;
                    assert!(
                        ((g - w).abs() / (p.cfg.collision_cost * p.dt)).fract() < 1e-3
                            || ((g - w).abs() / (p.cfg.collision_cost * p.dt)).fract() > 0.999,
                        "log {log}: sample {k}: cost {g} vs {w}"
                    );
                }
            }
            assert!(
                off <= p.cfg.samples / 200,
                "log {log}: {off} samples differ"
            );
            // Sample 0 is the nominal sequence itself.
            assert!((0..p.steps).all(|t| p.perturbation(0, t, 0) == 0.0));
        }
    }

    #[test]
    fn the_avx2_and_avx512_builds_of_the_kernel_give_identical_results() {
        for log in [true, false] {
            let (a, _, _) = cycle_into_a_wall(log, 0);
            for isa in [1, 2] {
                let (b, _, _) = cycle_into_a_wall(log, isa);
                assert_eq!(a.costs(), b.costs());
                assert_eq!(a.du, b.du);
                assert_eq!(a.u, b.u);
            }
        }
    }

    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| cycle_into_a_wall(true, 2).0.u)
        };
        assert_eq!(run(1), run(3));
    }

    #[test]
    fn perturbations_have_the_configured_distribution() {
        for log in [true, false] {
            let mut p = MppiPlanner::new(MppiConfig::default(), log);
            p.optimise(Pose2::default(), Vec2::new(3.0, 0.0));
            let noise = p.noise().clone();
            let (mu, s) = log_normal_params(noise.std);
            for ch in 0..2 {
                let xs: Vec<f64> = (1..p.cfg.samples)
                    .flat_map(|k| (0..p.steps).map(move |t| (k, t)))
                    .map(|(k, t)| p.perturbation(k, t, ch) as f64)
                    .collect();
                let m = xs.len() as f64;
                let mean = xs.iter().sum::<f64>() / m;
                let var = xs.iter().map(|x| x * x).sum::<f64>() / m;
                // E[(σ·LN·Z)²] = σ²·exp(2μ + 2s²) for the mixture, σ² for the Gaussian.
                let want = noise.std[ch].powi(2)
                    * if log {
                        (2.0 * mu + 2.0 * s * s).exp()
                    } else {
                        1.0
                    };
                assert!(
                    mean.abs() < 3e-3 * want.sqrt(),
                    "log {log} ch {ch}: mean {mean}"
                );
                assert!(
                    (var / want - 1.0).abs() < 5e-3,
                    "log {log} ch {ch}: variance {var} vs {want}"
                );
            }
        }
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

    /// Each critic against its formula evaluated in f64 on hand-picked values, and the
    /// properties the sum relies on.
    #[test]
    fn critics_are_their_formulas() {
        let close = |a: f32, b: f64| (a as f64 - b).abs() <= 1e-6 * (1.0 + b.abs());
        // Goal: 2·3² + 0.5·(−4)² = 26; zero at the goal; each weight scales its axis.
        assert!(close(goal_cost([2.0, 0.5], 3.0, -4.0), 26.0));
        assert_eq!(goal_cost([2.0, 0.5], 0.0, 0.0), 0.0);
        assert!(close(goal_cost([1.0, 0.0], 3.0, 100.0), 9.0));
        // Exploration: ½(1 − 1/ν) with ν = 1000, R = (5, 2), ε = (0.2, −0.3).
        let h = 0.5 * (1.0 - 1.0 / 1000.0);
        let want = h * (5.0 * 0.04 + 2.0 * 0.09);
        assert!(close(
            exploration_cost(h as f32, [5.0, 2.0], [0.2, -0.3]),
            want
        ));
        // With ν = 1 the exploration term vanishes (plain MPPI's control cost).
        assert_eq!(exploration_cost(0.0, [5.0, 2.0], [0.2, -0.3]), 0.0);
        // Cross term: R·ε·u = 5·0.2·0.8 + 2·(−0.3)·(−0.5) = 1.1; odd in ε.
        let c = nominal_cross_cost([5.0, 2.0], [0.2, -0.3], [0.8, -0.5]);
        assert!(close(c, 1.1));
        assert_eq!(nominal_cross_cost([5.0, 2.0], [-0.2, 0.3], [0.8, -0.5]), -c);
        // Collision: added once whichever probes are occupied, nothing when none is.
        assert_eq!(collision_cost(1.5, 0, 1000.0), 1.5);
        for occ in [1u8, 0b1010, 0xff] {
            assert_eq!(collision_cost(1.5, occ, 1000.0), 1001.5);
        }
        // The control cost of a sample, ½R(u + ε)² − ½Ru² + ½(1 − 1/ν)… (Williams et al.),
        // is the cross term plus the exploration term plus ½Rε²/ν: check the identity that
        // the kernel's split relies on, in f64.
        let (r, e, u, nu) = ([5.0f64, 2.0], [0.2f64, -0.3], [0.8f64, -0.5], 1000.0f64);
        let full: f64 = (0..2)
            .map(|k| {
                0.5 * r[k] * ((u[k] + e[k]).powi(2) - u[k] * u[k]) - 0.5 * r[k] * e[k] * e[k] / nu
            })
            .sum();
        let split = nominal_cross_cost([5.0, 2.0], [0.2, -0.3], [0.8, -0.5]) as f64
            + exploration_cost((0.5 * (1.0 - 1.0 / nu)) as f32, [5.0, 2.0], [0.2, -0.3]) as f64;
        assert!((full - split).abs() < 1e-6, "{full} {split}");
    }

    #[test]
    fn try_new_refuses_what_validate_refuses() {
        let bad = MppiConfig {
            v_min: 1.0,
            v_max: -1.0,
            ..Default::default()
        };
        let e = MppiPlanner::try_new(bad, true).err().expect("refused");
        assert!(e.to_string().contains("v_min"), "{e}");
        assert!(MppiPlanner::try_new(MppiConfig::default(), false).is_ok());
    }
}
