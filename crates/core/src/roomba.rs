//! Roomba-like discs in a walled rectangle: the moving obstacles of the paper's physical test.
//!
//! Each disc is a unicycle that switches between the behaviours a robot vacuum shows:
//! spiralling outward from where it starts, running straight, and following a wall. When it
//! bumps into a wall or another disc it stops, turns in place to a new heading pointing away
//! from the contact, and carries on (sometimes with a spell of wall following after a wall
//! bump). Contacts are resolved exactly (no overlap survives a step), so discs bounce off walls
//! and off each other. Everything random comes from the swarm's own seeded generator.

use crate::geom::{Aabb, Vec2, wrap_angle};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Behaviour parameters. Defaults give an iRobot Roomba: 0.33 m diameter, at most 0.5 m/s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoombaConfig {
    /// Disc radius (m).
    pub radius: f64,
    /// Each disc's cruising speed is drawn uniformly from [speed_min, speed_max] (m/s).
    pub speed_min: f64,
    /// Upper end of the cruising speed range (m/s).
    pub speed_max: f64,
    /// Turn rate when rotating in place after a bump (rad/s).
    pub turn_rate: f64,
    /// Spiral radius at the start of a spiral (m).
    pub spiral_radius0: f64,
    /// Growth of the spiral radius per second (m/s).
    pub spiral_growth: f64,
    /// Longest spiral before switching to a straight run (s).
    pub spiral_duration: f64,
    /// Probability that a wall bump starts a spell of wall following.
    pub wall_follow_prob: f64,
    /// Duration range of a wall-following spell (s).
    pub wall_follow_duration: [f64; 2],
    /// Gap kept between the disc and the wall while following it (m).
    pub wall_gap: f64,
    /// Probability that a disc starts with a spiral rather than a straight run.
    pub spiral_start_prob: f64,
}

impl Default for RoombaConfig {
    fn default() -> Self {
        RoombaConfig {
            radius: 0.165,
            speed_min: 0.3,
            speed_max: 0.5,
            turn_rate: 2.0,
            spiral_radius0: 0.15,
            spiral_growth: 0.04,
            spiral_duration: 20.0,
            wall_follow_prob: 0.35,
            wall_follow_duration: [5.0, 15.0],
            wall_gap: 0.03,
            spiral_start_prob: 0.4,
        }
    }
}

/// What a disc is doing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum RoombaMode {
    /// Spiralling outward; `elapsed` seconds into the spiral, turning left if `ccw`.
    Spiral {
        /// Seconds since the spiral began.
        elapsed: f64,
        /// Turning direction.
        ccw: bool,
    },
    /// Running straight.
    Straight,
    /// Following the nearest wall, keeping it on the left if `wall_left`.
    WallFollow {
        /// Seconds left in this spell.
        remaining: f64,
        /// Side the wall is kept on.
        wall_left: bool,
    },
    /// Turning in place towards `target`; then wall following if `then_follow` is set.
    Turn {
        /// Heading to reach (rad).
        target: f64,
        /// Start wall following (with this much time) once turned; `None` runs straight.
        then_follow: Option<(f64, bool)>,
    },
}

/// One disc.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Roomba {
    /// Centre (m).
    pub pos: Vec2,
    /// Heading (rad).
    pub yaw: f64,
    /// Cruising speed (m/s).
    pub speed: f64,
    /// Current behaviour.
    pub mode: RoombaMode,
    /// Current velocity (m/s), for observers.
    pub vel: Vec2,
}

/// A set of interacting discs inside a rectangle.
#[derive(Debug, Clone)]
pub struct RoombaSwarm {
    cfg: RoombaConfig,
    bounds: Aabb,
    discs: Vec<Roomba>,
    rng: Pcg64Mcg,
}

impl RoombaSwarm {
    /// Places `n` discs uniformly in `spawn` (inside `bounds`), without overlap and at least
    /// `keep_out_radius` from each point in `keep_out`, with random headings, speeds and
    /// starting behaviours. Fails if the discs do not fit after many attempts.
    pub fn new(
        cfg: RoombaConfig,
        bounds: Aabb,
        spawn: Aabb,
        n: usize,
        keep_out: &[Vec2],
        keep_out_radius: f64,
        seed: u64,
    ) -> Result<Self, crate::InvalidSetting> {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let r = cfg.radius;
        let lo = Vec2::new(
            spawn.min.x.max(bounds.min.x) + r,
            spawn.min.y.max(bounds.min.y) + r,
        );
        let hi = Vec2::new(
            spawn.max.x.min(bounds.max.x) - r,
            spawn.max.y.min(bounds.max.y) - r,
        );
        if !(lo.x < hi.x && lo.y < hi.y) {
            return Err("the Roomba spawn area is smaller than a disc".into());
        }
        let mut discs: Vec<Roomba> = Vec::with_capacity(n);
        let mut attempts = 0;
        while discs.len() < n {
            attempts += 1;
            if attempts > 100_000 {
                return Err(
                    format!("could not place {n} discs without overlap in the spawn area").into(),
                );
            }
            let p = Vec2::new(rng.random_range(lo.x..hi.x), rng.random_range(lo.y..hi.y));
            if discs.iter().any(|d| d.pos.dist(p) < 2.0 * r + 0.05) {
                continue;
            }
            if keep_out.iter().any(|k| k.dist(p) < keep_out_radius) {
                continue;
            }
            let speed = rng.random_range(cfg.speed_min..=cfg.speed_max);
            let mode = if rng.random_bool(cfg.spiral_start_prob) {
                RoombaMode::Spiral {
                    elapsed: 0.0,
                    ccw: rng.random_bool(0.5),
                }
            } else {
                RoombaMode::Straight
            };
            discs.push(Roomba {
                pos: p,
                yaw: rng.random_range(-PI..PI),
                speed,
                mode,
                vel: Vec2::ZERO,
            });
        }
        Ok(RoombaSwarm {
            cfg,
            bounds,
            discs,
            rng,
        })
    }

    /// The discs.
    pub fn discs(&self) -> &[Roomba] {
        &self.discs
    }

    /// Disc radius.
    pub fn radius(&self) -> f64 {
        self.cfg.radius
    }

    /// The walled rectangle.
    pub fn bounds(&self) -> Aabb {
        self.bounds
    }

    /// Advances every disc by `dt` and resolves contacts.
    pub fn step(&mut self, dt: f64) {
        let r = self.cfg.radius;
        let inner = Aabb::new(
            self.bounds.min + Vec2::new(r, r),
            self.bounds.max - Vec2::new(r, r),
        );
        for i in 0..self.discs.len() {
            let (v, w) = self.command(i, dt);
            let d = &mut self.discs[i];
            d.yaw = wrap_angle(d.yaw + w * dt);
            d.vel = Vec2::from_angle(d.yaw) * v;
            d.pos += d.vel * dt;
        }
        // Contacts: walls first, then pairs (in a fixed order, so runs are reproducible).
        let mut bumps: Vec<Option<(Vec2, bool)>> = vec![None; self.discs.len()];
        for (i, d) in self.discs.iter_mut().enumerate() {
            let mut n = Vec2::ZERO;
            if d.pos.x < inner.min.x {
                d.pos.x = inner.min.x;
                n.x += 1.0;
            }
            if d.pos.x > inner.max.x {
                d.pos.x = inner.max.x;
                n.x -= 1.0;
            }
            if d.pos.y < inner.min.y {
                d.pos.y = inner.min.y;
                n.y += 1.0;
            }
            if d.pos.y > inner.max.y {
                d.pos.y = inner.max.y;
                n.y -= 1.0;
            }
            if n != Vec2::ZERO {
                bumps[i] = Some((n.normalized().unwrap_or(Vec2::new(1.0, 0.0)), true));
            }
        }
        for i in 0..self.discs.len() {
            for j in i + 1..self.discs.len() {
                let delta = self.discs[j].pos - self.discs[i].pos;
                let dist = delta.norm();
                if dist < 2.0 * r {
                    let n = delta.normalized().unwrap_or(Vec2::new(1.0, 0.0));
                    let push = (2.0 * r - dist) * 0.5 + 1e-9;
                    self.discs[i].pos -= n * push;
                    self.discs[j].pos += n * push;
                    bumps[i] = Some((-n, false));
                    bumps[j] = Some((n, false));
                }
            }
        }
        // A push between discs may have moved one into a wall; clamp again (no new bump).
        for d in &mut self.discs {
            d.pos.x = d.pos.x.clamp(inner.min.x, inner.max.x);
            d.pos.y = d.pos.y.clamp(inner.min.y, inner.max.y);
        }
        for (i, b) in bumps.into_iter().enumerate() {
            if let Some((normal, wall)) = b {
                self.bump(i, normal, wall);
            }
        }
    }

    /// The (v, ω) disc `i` drives with this step, updating its behaviour's clock.
    fn command(&mut self, i: usize, dt: f64) -> (f64, f64) {
        let cfg = &self.cfg;
        let bounds = self.bounds;
        let d = &mut self.discs[i];
        match d.mode {
            RoombaMode::Spiral { elapsed, ccw } => {
                let radius = cfg.spiral_radius0 + cfg.spiral_growth * elapsed;
                let w = d.speed / radius * if ccw { 1.0 } else { -1.0 };
                d.mode = if elapsed + dt > cfg.spiral_duration {
                    RoombaMode::Straight
                } else {
                    RoombaMode::Spiral {
                        elapsed: elapsed + dt,
                        ccw,
                    }
                };
                (d.speed, w)
            }
            RoombaMode::Straight => (d.speed, 0.0),
            RoombaMode::Turn {
                target,
                then_follow,
            } => {
                let err = wrap_angle(target - d.yaw);
                let max_step = cfg.turn_rate * dt;
                if err.abs() <= max_step {
                    d.mode = match then_follow {
                        Some((remaining, wall_left)) => RoombaMode::WallFollow {
                            remaining,
                            wall_left,
                        },
                        None => RoombaMode::Straight,
                    };
                    (0.0, err / dt)
                } else {
                    (0.0, cfg.turn_rate * err.signum())
                }
            }
            RoombaMode::WallFollow {
                remaining,
                wall_left,
            } => {
                if remaining <= 0.0 {
                    d.mode = RoombaMode::Straight;
                    return (d.speed, 0.0);
                }
                d.mode = RoombaMode::WallFollow {
                    remaining: remaining - dt,
                    wall_left,
                };
                // The nearest wall and its inward normal.
                let gaps = [
                    (d.pos.x - bounds.min.x, Vec2::new(1.0, 0.0)),
                    (bounds.max.x - d.pos.x, Vec2::new(-1.0, 0.0)),
                    (d.pos.y - bounds.min.y, Vec2::new(0.0, 1.0)),
                    (bounds.max.y - d.pos.y, Vec2::new(0.0, -1.0)),
                ];
                let (gap, normal) =
                    gaps.iter()
                        .copied()
                        .fold(
                            (f64::INFINITY, Vec2::ZERO),
                            |a, b| if b.0 < a.0 { b } else { a },
                        );
                // Travel direction with the wall on the requested side.
                let along = if wall_left {
                    normal.perp()
                } else {
                    normal.perp() * -1.0
                };
                let surface_gap = gap - cfg.radius;
                // Steer along the wall, leaning towards it when too far and away when too close.
                let lean = ((surface_gap - cfg.wall_gap) * 2.0).clamp(-0.6, 0.6);
                let desired = (along - normal * lean).angle();
                let w = (3.0 * wrap_angle(desired - d.yaw)).clamp(-cfg.turn_rate, cfg.turn_rate);
                (d.speed, w)
            }
        }
    }

    /// Reaction to a contact with inward normal `normal` (pointing away from what was hit).
    fn bump(&mut self, i: usize, normal: Vec2, wall: bool) {
        let cfg = self.cfg.clone();
        let turn_spread = 75f64.to_radians();
        let mode = self.discs[i].mode;
        let new_mode = match mode {
            // Already turning away: keep at it.
            RoombaMode::Turn { .. } => mode,
            RoombaMode::WallFollow {
                remaining,
                wall_left,
            } if wall => {
                // A corner or the followed wall itself: turn to run along the new wall.
                let along = if wall_left {
                    normal.perp()
                } else {
                    normal.perp() * -1.0
                };
                RoombaMode::Turn {
                    target: (along + normal * 0.3).angle(),
                    then_follow: Some((remaining, wall_left)),
                }
            }
            _ => {
                let target = normal.angle() + self.rng.random_range(-turn_spread..turn_spread);
                let then_follow = if wall && self.rng.random_bool(cfg.wall_follow_prob) {
                    let [a, b] = cfg.wall_follow_duration;
                    let duration = self.rng.random_range(a..=b);
                    let wall_left = self.rng.random_bool(0.5);
                    Some((duration, wall_left))
                } else {
                    None
                };
                RoombaMode::Turn {
                    target: wrap_angle(target),
                    then_follow,
                }
            }
        };
        self.discs[i].mode = new_mode;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arena() -> Aabb {
        Aabb::new(Vec2::ZERO, Vec2::new(8.2, 4.3))
    }

    fn swarm(seed: u64) -> RoombaSwarm {
        RoombaSwarm::new(
            RoombaConfig::default(),
            arena(),
            arena(),
            11,
            &[],
            0.0,
            seed,
        )
        .unwrap()
    }

    #[test]
    fn discs_stay_inside_apart_and_within_speed() {
        let mut s = swarm(3);
        let r = s.radius();
        let mut seen = [false; 4];
        for _ in 0..20_000 {
            s.step(0.01);
            for (i, d) in s.discs().iter().enumerate() {
                assert!(d.pos.x >= r - 1e-9 && d.pos.x <= 8.2 - r + 1e-9);
                assert!(d.pos.y >= r - 1e-9 && d.pos.y <= 4.3 - r + 1e-9);
                assert!(d.vel.norm() <= 0.5 + 1e-9);
                for e in &s.discs()[i + 1..] {
                    // Overlap can only come from a disc pushed into a wall and clamped back.
                    assert!(d.pos.dist(e.pos) > 2.0 * r - 0.02, "discs overlap");
                }
                seen[match d.mode {
                    RoombaMode::Spiral { .. } => 0,
                    RoombaMode::Straight => 1,
                    RoombaMode::WallFollow { .. } => 2,
                    RoombaMode::Turn { .. } => 3,
                }] = true;
            }
        }
        assert_eq!(seen, [true; 4], "every behaviour should occur in 200 s");
    }

    #[test]
    fn same_seed_same_motion() {
        let mut a = swarm(9);
        let mut b = swarm(9);
        let mut c = swarm(10);
        for _ in 0..3000 {
            a.step(0.01);
            b.step(0.01);
            c.step(0.01);
        }
        assert_eq!(a.discs(), b.discs());
        assert_ne!(a.discs(), c.discs());
    }

    #[test]
    fn wall_following_keeps_close_to_the_wall() {
        let cfg = RoombaConfig::default();
        let mut s = RoombaSwarm::new(cfg.clone(), arena(), arena(), 1, &[], 0.0, 1).unwrap();
        s.discs[0] = Roomba {
            pos: Vec2::new(4.0, 0.3),
            yaw: 0.0,
            speed: 0.4,
            mode: RoombaMode::WallFollow {
                remaining: 8.0,
                wall_left: false,
            },
            vel: Vec2::ZERO,
        };
        let mut far = 0.0f64;
        for _ in 0..400 {
            s.step(0.01);
            far = far.max(s.discs[0].pos.y - cfg.radius);
        }
        // It should have moved along the bottom wall, never straying far from it.
        assert!(s.discs[0].pos.x > 5.0, "{:?}", s.discs[0]);
        assert!(far < 0.2, "gap reached {far}");
    }
}
