//! The moving obstacles of a world, advanced together in time.
//!
//! A field holds scripted discs (whose position is a function of time: static, constant
//! velocity, keyframes) and optionally a swarm of interacting Roomba discs (which must be
//! stepped). It is `Clone`, so a privileged observer can copy it and run it forward to see
//! the future without disturbing the simulation.

use crate::geom::{Circle, Vec2};
use crate::lidar::Scene;
use crate::motion::Motion;
use crate::roomba::RoombaSwarm;
use serde::{Deserialize, Serialize};

/// A disc whose centre follows a [`Motion`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScriptedDisc {
    /// Radius (m).
    pub radius: f64,
    /// How the centre moves.
    pub motion: Motion,
}

/// All moving obstacles of a world at the current time.
#[derive(Debug, Clone)]
pub struct ObstacleField {
    time: f64,
    scripted: Vec<ScriptedDisc>,
    swarm: Option<RoombaSwarm>,
    circles: Vec<Circle>,
}

impl ObstacleField {
    /// A field at time 0.
    pub fn new(scripted: Vec<ScriptedDisc>, swarm: Option<RoombaSwarm>) -> Self {
        let mut f = ObstacleField {
            time: 0.0,
            scripted,
            swarm,
            circles: Vec::new(),
        };
        f.refresh();
        f
    }

    /// World time of the current state (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Number of obstacles.
    pub fn len(&self) -> usize {
        self.scripted.len() + self.swarm.as_ref().map_or(0, |s| s.discs().len())
    }

    /// True when there are no obstacles.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The scripted discs.
    pub fn scripted(&self) -> &[ScriptedDisc] {
        &self.scripted
    }

    /// The Roomba swarm, if any.
    pub fn swarm(&self) -> Option<&RoombaSwarm> {
        self.swarm.as_ref()
    }

    /// Advances the field by `dt`.
    pub fn step(&mut self, dt: f64) {
        self.time += dt;
        if let Some(s) = &mut self.swarm {
            s.step(dt);
        }
        self.refresh();
    }

    /// The obstacles as discs at the current time (scripted first, then the swarm).
    pub fn circles(&self) -> &[Circle] {
        &self.circles
    }

    /// Current velocity of every obstacle, in the order of [`Self::circles`].
    pub fn velocities(&self) -> Vec<Vec2> {
        let mut v: Vec<Vec2> = self
            .scripted
            .iter()
            .map(|d| d.motion.velocity(self.time))
            .collect();
        if let Some(s) = &self.swarm {
            v.extend(s.discs().iter().map(|d| d.vel));
        }
        v
    }

    /// Appends the obstacles to a LiDAR scene.
    pub fn add_to_scene(&self, scene: &mut Scene) {
        scene.circles.extend_from_slice(&self.circles);
    }

    fn refresh(&mut self) {
        self.circles.clear();
        let t = self.time;
        self.circles.extend(
            self.scripted
                .iter()
                .map(|d| Circle::new(d.motion.position(t), d.radius)),
        );
        if let Some(s) = &self.swarm {
            let r = s.radius();
            self.circles
                .extend(s.discs().iter().map(|d| Circle::new(d.pos, r)));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scripted_positions_follow_time() {
        let mut f = ObstacleField::new(
            vec![ScriptedDisc {
                radius: 0.5,
                motion: Motion::ConstantVelocity {
                    p0: Vec2::new(1.0, 0.0),
                    v: Vec2::new(0.0, 2.0),
                },
            }],
            None,
        );
        for _ in 0..50 {
            f.step(0.01);
        }
        assert!((f.circles()[0].center - Vec2::new(1.0, 1.0)).norm() < 1e-9);
        assert_eq!(f.velocities()[0], Vec2::new(0.0, 2.0));
    }
}
