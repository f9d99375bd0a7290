//! Diverse, fast hallucinations that still explain the plan: propose obstacles broadly and
//! keep those the decoder agrees with.
//!
//! The learned model collapses to one slow obstacle per window that escorts the robot (the
//! mode collapse the paper reports). Two proposals replace its draws here, both checked by
//! the same acceptance test:
//!
//! - **critical** (the original Dyna-LfLH data generation, LfH-CP's
//!   `render_demo_2D`): the model's obstacle gives a *critical point*, its centre at the
//!   instant it comes closest to the recorded plan; a new velocity is drawn broadly (speed
//!   uniform in `speed`, heading uniform over the circle) and the obstacle is rolled out
//!   through that point at that instant;
//! - **broad** (no model): the critical instant is uniform in `critical_time`, the critical
//!   point is the no-avoidance straight line r₀ → r₁₆ at that instant plus isotropic
//!   Gaussian noise (σ = `position_std`), and the velocity is drawn as above.
//!
//! Acceptance, for every obstacle of a set and then for the set: (1) collision-free, the
//! obstacle's surface stays more than `reject_clearance` from the recorded robot at the same
//! instant over the whole window (r₀ and the 106 label samples); (2) relevant, it comes
//! within `relevance` of the robot at some instant; (3) consistent, the decoder's re-plan
//! against the set is no further from the recorded plan (RMS position error) than the
//! no-obstacle re-plan plus `max_extra_rms` where the no-obstacle re-plan is within
//! `explain_floor` of the recording, and no further than (1 − `min_explained`) times the
//! no-obstacle error where it is not (so with `min_explained` = 0 a set may not make a
//! curved plan's re-plan worse at all): the recorded manoeuvre is still what the convex
//! planner would do among these obstacles. The decoder takes 30–60 µs per window, so tens
//! of thousands of windows × tens of draws stay in seconds.

use crate::decoder::{Decoder, Obstacle, Shape};
use crate::halluc::data::{Prepared, centre_at, label_path, surface_clearance};
use crate::halluc::sample::{ObstacleSet, SampleConfig, SampleCounts, recon_with};
use crate::recon::ReconWeights;
use lflh_core::plan::{NUM_CONTROL_POINTS, SplineBasis, reference_time};
use lflh_core::rng::{Rng, rng_for};
use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Where a set's obstacles come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Proposal {
    /// The learned model's draws, LfLH's clearance test only (the paper's pipeline).
    #[default]
    Model,
    /// The model's critical point with a broadly drawn velocity, decoder-checked.
    Critical,
    /// Model-free: a critical point near the straight line, broad velocity, decoder-checked.
    Broad,
    /// Model-free obstacles that matter: each would hit the robot had it driven straight at
    /// full speed towards the window's end (`default_speed` along r₀ → r₁₆) but misses the
    /// recorded motion, so the recorded deviation (turning, slowing) is what avoids it; a
    /// share `neutral_share` of the draws are broad ones (consistent, hitting nothing).
    Counterfactual,
    /// Counterfactual obstacles for a goal of the set's own: the goal is the direction
    /// r₀ → r₁₆ turned by an angle uniform in ±`detour_deg`, the obstacle would hit the robot
    /// had it driven straight at full speed towards that goal, and misses the recorded
    /// motion. The set carries its goal, and the planner is trained with it, so the network
    /// sees a goal that is blocked and the recorded motion that goes round the obstacle
    /// (as at deployment, where the goal lies on the global path and not on the recorded
    /// avoidance). Neutral draws keep the data set's goal.
    Detour,
}

impl std::str::FromStr for Proposal {
    type Err = lflh_core::InvalidSetting;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "model" => Ok(Proposal::Model),
            "critical" => Ok(Proposal::Critical),
            "broad" => Ok(Proposal::Broad),
            "counterfactual" => Ok(Proposal::Counterfactual),
            "detour" => Ok(Proposal::Detour),
            _ => Err(format!(
                "unknown proposal {s:?} (expected model, critical, broad, counterfactual or detour)"
            )
            .into()),
        }
    }
}

/// Settings of the critical and broad proposals and their acceptance test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BroadConfig {
    /// Obstacle speed range (m/s), uniform.
    pub speed: [f64; 2],
    /// Range of the critical instant (s after the window's t = 0), uniform (broad only).
    pub critical_time: [f64; 2],
    /// σ of the critical point around the straight line (m, broad only).
    pub position_std: f64,
    /// An obstacle must come this close (surface to robot centre, same instant) (m).
    pub relevance: f64,
    /// Largest RMS position error the set may add to the no-obstacle re-plan where that one
    /// is within `explain_floor` of the recording (m).
    pub max_extra_rms: f64,
    /// Where the no-obstacle re-plan misses the recording by more than `explain_floor` (RMS,
    /// m), the set must remove at least this share of that error (0: it may not add any).
    pub min_explained: f64,
    /// See `min_explained` (m).
    pub explain_floor: f64,
    /// Speed of the no-avoidance default motion of the counterfactual proposal (m/s).
    pub default_speed: f64,
    /// σ of its critical point around the default motion (m).
    pub default_std: f64,
    /// Share of counterfactual *draws* made as broad ones instead (they pass the tests more
    /// often: with 0.15, about half of the kept sets are such neutral ones).
    pub neutral_share: f64,
    /// Largest turn of the detour proposal's goal from r₀ → r₁₆ (degrees, uniform in ±).
    pub detour_deg: f64,
    /// Counterfactual and detour sets: the second obstacle must also block the recorded
    /// motion's mirror image across the default motion's line (the other way round the first
    /// obstacle), so that the recorded side is the one way past (needs `obstacles` ≥ 2).
    pub block_mirror: bool,
    /// Relabel sets that carry a goal (detour) with the recorded motion that is best among
    /// windows with a similar start (speed within 0.1 m/s, yaw rate within 0.2 rad/s): of
    /// up to 256 such windows whose recorded motion, started from this window's pose,
    /// clears the set's obstacles, the one that gets furthest towards the goal.
    pub relabel: bool,
    /// Obstacles per set for the broad proposal (the critical one takes the model's).
    pub obstacles: usize,
    /// Their radius (m).
    pub radius: f64,
}

impl Default for BroadConfig {
    fn default() -> Self {
        BroadConfig {
            speed: [0.0, 2.0],
            critical_time: [0.2, 2.1],
            position_std: 0.6,
            relevance: 1.0,
            max_extra_rms: 0.03,
            min_explained: 0.0,
            explain_floor: 0.1,
            default_speed: 1.0,
            default_std: 0.3,
            neutral_share: 0.15,
            detour_deg: 45.0,
            block_mirror: false,
            relabel: false,
            obstacles: 1,
            radius: 0.5,
        }
    }
}

impl BroadConfig {
    /// Checks the values the types cannot.
    pub fn validate(&self) -> Result<(), lflh_core::InvalidSetting> {
        let ok = self.speed[0] >= 0.0
            && self.speed[1] >= self.speed[0]
            && self.critical_time[1] >= self.critical_time[0]
            && self.critical_time[0] >= 0.0
            && self.position_std >= 0.0
            && self.relevance > 0.0
            && self.max_extra_rms >= 0.0
            && (0.0..1.0).contains(&self.min_explained)
            && self.explain_floor >= 0.0
            && self.default_speed > 0.0
            && self.default_std >= 0.0
            && (0.0..=1.0).contains(&self.neutral_share)
            && (0.0..=180.0).contains(&self.detour_deg)
            && self.radius > 0.0
            && (1..=20).contains(&self.obstacles);
        if ok && self.block_mirror && self.obstacles < 2 {
            Err(format!(
                "sample.broad.block_mirror needs a second obstacle: set sample.broad.obstacles to 2 or more (got {})",
                self.obstacles
            ).into())
        } else if ok {
            Ok(())
        } else {
            Err("sample.broad: speed and critical_time must be [low, high] with 0 ≤ low ≤ high, \
                 position_std, max_extra_rms and explain_floor ≥ 0, min_explained in [0, 1), relevance, default_speed and radius > 0, \
                 default_std ≥ 0, neutral_share in [0, 1], detour_deg in [0, 180], obstacles 1 … 20"
                .into())
        }
    }
}

/// A velocity drawn broadly: speed uniform in `speed`, heading uniform.
fn broad_velocity(cfg: &BroadConfig, rng: &mut Rng) -> [f64; 2] {
    let s = if cfg.speed[1] > cfg.speed[0] {
        rng.random_range(cfg.speed[0]..=cfg.speed[1])
    } else {
        cfg.speed[0]
    };
    let h = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
    [s * h.cos(), s * h.sin()]
}

/// The instant in [0, 2.1] s at which `o` comes closest to the recorded robot, and its
/// centre then: the obstacle's critical point.
pub fn critical_point(o: &Obstacle, p: &Prepared) -> (f64, [f64; 2]) {
    let mut best = (f64::INFINITY, 0.0);
    for (t, q) in label_path(p) {
        let c = centre_at(o, t);
        let d = (q[0] - c[0]).hypot(q[1] - c[1]);
        if d < best.0 {
            best = (d, t);
        }
    }
    (best.1, centre_at(o, best.1))
}

/// An obstacle through `point` at instant `t` with velocity `v`.
fn through(point: [f64; 2], t: f64, v: [f64; 2], radius: f64) -> Obstacle {
    Obstacle {
        p0: [point[0] - v[0] * t, point[1] - v[1] * t],
        v,
        shape: Shape::Circle(radius),
    }
}

/// A critical instant, uniform in `critical_time`.
fn critical_instant(cfg: &BroadConfig, rng: &mut Rng) -> f64 {
    let [lo, hi] = cfg.critical_time;
    if hi > lo {
        rng.random_range(lo..=hi)
    } else {
        lo
    }
}

/// An obstacle with a broad velocity whose centre at instant `t` is `c` plus isotropic
/// Gaussian noise of σ = `std`.
fn obstacle_near(cfg: &BroadConfig, c: [f64; 2], std: f64, t: f64, rng: &mut Rng) -> Obstacle {
    let nx: f64 = StandardNormal.sample(rng);
    let ny: f64 = StandardNormal.sample(rng);
    let point = [c[0] + std * nx, c[1] + std * ny];
    through(point, t, broad_velocity(cfg, rng), cfg.radius)
}

/// The broad proposal's obstacle: a critical point near the straight line r₀ → r₁₆.
fn broad_obstacle(cfg: &BroadConfig, p: &Prepared, rng: &mut Rng) -> Obstacle {
    let t = critical_instant(cfg, rng);
    let (t0, t1) = (reference_time(0), reference_time(NUM_CONTROL_POINTS - 1));
    let f = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
    let (a, b) = (p.refs[0], p.refs[NUM_CONTROL_POINTS - 1]);
    let c = [a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f];
    obstacle_near(cfg, c, cfg.position_std, t, rng)
}

/// The unit vector from the robot at t = 0 towards the window's end r₁₆ (ahead if r₁₆ is
/// at the robot).
pub fn chord_direction(p: &Prepared) -> [f64; 2] {
    let b = p.refs[NUM_CONTROL_POINTS - 1];
    let n = b[0].hypot(b[1]);
    if n > 1e-6 {
        [b[0] / n, b[1] / n]
    } else {
        [1.0, 0.0]
    }
}

/// The counterfactual default motion at `t`: from the origin (the robot at t = 0) at
/// `default_speed` along the unit vector `d`.
fn default_position(cfg: &BroadConfig, d: [f64; 2], t: f64) -> [f64; 2] {
    [d[0] * cfg.default_speed * t, d[1] * cfg.default_speed * t]
}

/// The detour proposal's goal: the chord direction turned by an angle uniform in
/// ±`detour_deg`.
fn detour_goal(cfg: &BroadConfig, p: &Prepared, rng: &mut Rng) -> [f64; 2] {
    let [x, y] = chord_direction(p);
    let m = cfg.detour_deg.to_radians();
    let a = if m > 0.0 {
        rng.random_range(-m..=m)
    } else {
        0.0
    };
    let (s, c) = a.sin_cos();
    [x * c - y * s, x * s + y * c]
}

/// The counterfactual proposal's obstacle: on the default motion along `d` at a random
/// instant, with a broad velocity.
fn counterfactual_obstacle(cfg: &BroadConfig, d: [f64; 2], rng: &mut Rng) -> Obstacle {
    let t = critical_instant(cfg, rng);
    obstacle_near(cfg, default_position(cfg, d, t), cfg.default_std, t, rng)
}

/// The recorded motion's label path mirrored across the line through the origin along `d`.
fn mirrored_path(p: &Prepared, d: [f64; 2]) -> impl Iterator<Item = (f64, [f64; 2])> + '_ {
    label_path(p).map(move |(t, q)| {
        let a = 2.0 * (q[0] * d[0] + q[1] * d[1]);
        (t, [a * d[0] - q[0], a * d[1] - q[1]])
    })
}

/// An obstacle on the mirrored recorded motion at a random instant, with a broad velocity.
fn mirror_obstacle(cfg: &BroadConfig, p: &Prepared, d: [f64; 2], rng: &mut Rng) -> Obstacle {
    let t = critical_instant(cfg, rng);
    let k = ((t / 0.02).round() as usize).min(p.target.pos.len().saturating_sub(1));
    let (t, c) = mirrored_path(p, d).nth(k).unwrap_or((0.0, [0.0, 0.0]));
    obstacle_near(cfg, c, cfg.default_std, t, rng)
}

/// Whether `o` touches the recorded motion's mirror image across the line along `d`.
pub fn hits_mirror(p: &Prepared, d: [f64; 2], o: &Obstacle) -> bool {
    surface_clearance(o, mirrored_path(p, d)) <= 0.0
}

/// Whether `o` touches the default motion along `d` at some instant of the window
/// (0 … 2.1 s).
pub fn hits_default(cfg: &BroadConfig, d: [f64; 2], o: &Obstacle) -> bool {
    let path = (0..106).map(|k| {
        let t = k as f64 * 0.02;
        (t, default_position(cfg, d, t))
    });
    surface_clearance(o, path) <= 0.0
}

/// What the acceptance test needs of one window, computed once.
pub struct WindowCheck {
    none_rms: Option<f64>,
}

/// RMS position error of the decoder's re-plan of `p` against `set` (`None` if it fails).
pub fn replan_rms(
    decoder: &Decoder,
    basis: &SplineBasis,
    p: &Prepared,
    set: &[Obstacle],
) -> Option<f64> {
    let w = ReconWeights {
        position: 1.0,
        speed: 0.0,
        yaw_rate: 0.0,
    };
    let l = recon_with(decoder, basis, &w, p, set)?;
    // The position term is ½Σ‖e‖².
    Some((2.0 * l.position / basis.times.len() as f64).sqrt())
}

impl WindowCheck {
    /// The no-obstacle re-plan's error of `p`.
    pub fn new(decoder: &Decoder, basis: &SplineBasis, p: &Prepared) -> Self {
        WindowCheck {
            none_rms: replan_rms(decoder, basis, p, &[]),
        }
    }
}

/// Why a proposed obstacle or set was turned down.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Kept.
    Accepted,
    /// It touches the recorded robot (closer than the reject clearance).
    Collides,
    /// It never comes within the relevance distance.
    Irrelevant,
    /// The decoder's re-plan departs from the recording.
    Inconsistent,
}

/// The per-obstacle tests (collision, relevance).
pub fn check_obstacle(
    scfg: &SampleConfig,
    cfg: &BroadConfig,
    p: &Prepared,
    o: &Obstacle,
) -> Verdict {
    let first = std::iter::once((reference_time(0), p.refs[0]));
    let d = surface_clearance(o, first.chain(label_path(p)));
    if d <= scfg.reject_clearance {
        Verdict::Collides
    } else if d > cfg.relevance {
        Verdict::Irrelevant
    } else {
        Verdict::Accepted
    }
}

/// The set test (decoder consistency).
pub fn check_set(
    cfg: &BroadConfig,
    decoder: &Decoder,
    basis: &SplineBasis,
    w: &WindowCheck,
    p: &Prepared,
    set: &[Obstacle],
) -> Verdict {
    match (w.none_rms, replan_rms(decoder, basis, p, set)) {
        (Some(none), Some(with)) if with <= none + cfg.max_extra_rms => {
            if none > cfg.explain_floor && with > (1.0 - cfg.min_explained) * none {
                Verdict::Inconsistent
            } else {
                Verdict::Accepted
            }
        }
        _ => Verdict::Inconsistent,
    }
}

/// Counts of the acceptance test, by reason.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RejectCounts {
    /// Obstacles that touched the robot.
    pub collides: usize,
    /// Obstacles that never came near.
    pub irrelevant: usize,
    /// Sets the decoder disagreed with.
    pub inconsistent: usize,
}

/// Draws S accepted sets per window (every `stride`-th) with the critical or broad proposal.
/// `model_sets(window_index, try)` gives the model's draw for the critical proposal (ignored
/// by the broad one). Every draw is seeded by (seed, window, try), so results do not depend
/// on threads or batching. `progress` gets windows finished.
pub fn sample_proposed(
    proposal: Proposal,
    data: &[Prepared],
    scfg: &SampleConfig,
    cfg: &BroadConfig,
    decoder: &Decoder,
    model_sets: &(dyn Fn(&Prepared, usize) -> Vec<Obstacle> + Sync),
    progress: &(dyn Fn(usize) + Sync),
) -> (Vec<ObstacleSet>, SampleCounts, RejectCounts) {
    let s = scfg.samples_per_window.max(1);
    let max_tries = scfg.max_tries_factor.max(1) * s;
    let basis = SplineBasis::label();
    let chosen: Vec<&Prepared> = data.iter().step_by(scfg.stride.max(1)).collect();
    let per: Vec<(Vec<ObstacleSet>, SampleCounts, RejectCounts)> = chosen
        .par_chunks(64)
        .flat_map_iter(|chunk| {
            let out: Vec<_> = chunk
                .iter()
                .map(|p| {
                    let check = WindowCheck::new(decoder, &basis, p);
                    let mut c = SampleCounts {
                        windows: 1,
                        ..Default::default()
                    };
                    let mut r = RejectCounts::default();
                    let mut sets = Vec::new();
                    for k in 0..max_tries {
                        if sets.len() == s {
                            break;
                        }
                        let mut rng = rng_for(scfg.seed, &[23, p.index as u64, k as u64]);
                        // Counterfactual and detour sets: the first obstacle matters, unless
                        // this set is one of the neutral share.
                        let matters =
                            matches!(proposal, Proposal::Counterfactual | Proposal::Detour);
                        let neutral = matters && rng.random_bool(cfg.neutral_share);
                        // The direction the no-avoidance motion would take, and the goal the
                        // set carries (detour sets only).
                        let (dir, goal) = if proposal == Proposal::Detour && !neutral {
                            let g = detour_goal(cfg, p, &mut rng);
                            (g, Some(g))
                        } else {
                            (chord_direction(p), None)
                        };
                        let set: Vec<Obstacle> = match proposal {
                            Proposal::Broad => (0..cfg.obstacles)
                                .map(|_| broad_obstacle(cfg, p, &mut rng))
                                .collect(),
                            Proposal::Counterfactual | Proposal::Detour => (0..cfg.obstacles)
                                .map(|i| {
                                    if i == 0 && !neutral {
                                        counterfactual_obstacle(cfg, dir, &mut rng)
                                    } else if i == 1 && !neutral && cfg.block_mirror {
                                        mirror_obstacle(cfg, p, dir, &mut rng)
                                    } else {
                                        broad_obstacle(cfg, p, &mut rng)
                                    }
                                })
                                .collect(),
                            _ => model_sets(p, k)
                                .iter()
                                .map(|o| {
                                    let (t, point) = critical_point(o, p);
                                    let radius = match o.shape {
                                        Shape::Circle(r) => r,
                                        Shape::Ellipse([a, b]) => a.max(b),
                                    };
                                    through(point, t, broad_velocity(cfg, &mut rng), radius)
                                })
                                .collect(),
                        };
                        c.draws += 1;
                        let mut verdict = Verdict::Accepted;
                        for o in &set {
                            verdict = check_obstacle(scfg, cfg, p, o);
                            if verdict != Verdict::Accepted {
                                break;
                            }
                        }
                        if verdict == Verdict::Accepted
                            && matters
                            && !neutral
                            && (!hits_default(cfg, dir, &set[0])
                                || (cfg.block_mirror && !hits_mirror(p, dir, &set[1])))
                        {
                            verdict = Verdict::Irrelevant;
                        }
                        if verdict == Verdict::Accepted {
                            verdict = check_set(cfg, decoder, &basis, &check, p, &set);
                        }
                        match verdict {
                            Verdict::Accepted => sets.push(ObstacleSet {
                                window: p.index,
                                sample: sets.len(),
                                obstacles: set,
                                goal,
                                label: None,
                            }),
                            Verdict::Collides => r.collides += 1,
                            Verdict::Irrelevant => r.irrelevant += 1,
                            Verdict::Inconsistent => r.inconsistent += 1,
                        }
                    }
                    c.rejected = c.draws - sets.len();
                    c.accepted = sets.len();
                    if sets.len() < s {
                        c.windows_short = 1;
                    }
                    (sets, c, r)
                })
                .collect();
            progress(chunk.len());
            out
        })
        .collect();
    let mut sets = Vec::new();
    let mut counts = SampleCounts::default();
    let mut rejects = RejectCounts::default();
    for (s, c, r) in per {
        sets.extend(s);
        counts.add(&c);
        rejects.collides += r.collides;
        rejects.irrelevant += r.irrelevant;
        rejects.inconsistent += r.inconsistent;
    }
    if cfg.relabel {
        relabel(&mut sets, data, scfg);
    }
    (sets, counts, rejects)
}

/// Start-state bucket of a window: its speed in 0.1 m/s and yaw rate in 0.2 rad/s steps.
fn start_bucket(p: &Prepared) -> (i64, i64) {
    (
        (p.target.v[0] / 0.1).round() as i64,
        (p.target.omega[0] / 0.2).round() as i64,
    )
}

/// See [`BroadConfig::relabel`]. Seeded per set, so the result does not depend on threads.
pub fn relabel(sets: &mut [ObstacleSet], data: &[Prepared], scfg: &SampleConfig) {
    let mut buckets: std::collections::HashMap<(i64, i64), Vec<usize>> = Default::default();
    for (i, p) in data.iter().enumerate() {
        buckets.entry(start_bucket(p)).or_default().push(i);
    }
    let by_index: std::collections::HashMap<usize, usize> =
        data.iter().enumerate().map(|(i, p)| (p.index, i)).collect();
    sets.par_iter_mut().for_each(|set| {
        let (Some(g), Some(&own)) = (set.goal, by_index.get(&set.window)) else {
            return;
        };
        let Some(cands) = buckets.get(&start_bucket(&data[own])) else {
            return;
        };
        let progress = |p: &Prepared| {
            let e = p.target.pos[p.target.pos.len() - 1];
            e.x * g[0] + e.y * g[1]
        };
        let clear = |p: &Prepared| {
            // Every third label instant: 0.06 s, well under an obstacle's 0.3 m margin at 2 m/s.
            set.obstacles
                .iter()
                .all(|o| surface_clearance(o, label_path(p).step_by(3)) > scfg.reject_clearance)
        };
        let mut rng = rng_for(scfg.seed, &[29, set.window as u64, set.sample as u64]);
        let n = cands.len();
        let mut best = (progress(&data[own]), own);
        for k in 0..n.min(256) {
            // Every candidate when there are few, else 256 drawn with replacement.
            let c = if n <= 256 {
                cands[k]
            } else {
                cands[rng.random_range(0..n)]
            };
            let q = progress(&data[c]);
            if q > best.0 + 1e-9 && clear(&data[c]) {
                best = (q, c);
            }
        }
        if best.1 != own {
            set.label = Some(data[best.1].index);
        }
    });
}
