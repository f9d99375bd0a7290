//! The Roomba arena: the paper's physical test (an enclosed 8.2 × 4.3 m area with 11 Roombas)
//! rebuilt in simulation.
//!
//! The paper gives the arena size, the number and size of the discs, their top speed and
//! behaviours, and that the robot crosses the long side. The rest is chosen here and
//! documented: the arena spans x ∈ [0, 8.2], y ∈ [0, 4.3] (inner faces of 0.1 m walls); the
//! robot starts at (0.6, 2.15) facing +x and must reach within 0.5 m of (7.6, 2.15) within
//! 60 s (7 m at a cautious 0.3 m/s would take 23 s); the Roombas start uniformly over
//! x ∈ [1.5, 6.7] (never within 1 m of the start or goal) with random headings, speeds in
//! [0.3, 0.5] m/s and a random starting behaviour, all drawn from the trial's seed.

use crate::error::SimError;
use crate::world::{Task, World, static_global_path};
use lflh_core::InvalidSetting;
use lflh_core::field::ObstacleField;
use lflh_core::roomba::{RoombaConfig, RoombaSwarm};
use lflh_core::{Aabb, Pose2, Vec2};
use lflh_planners::global::GlobalPlannerConfig;
use serde::{Deserialize, Serialize};

/// Arena layout and task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArenaConfig {
    /// Inner size (m): length along x, width along y.
    pub size: [f64; 2],
    /// Wall thickness (m), outside the inner area.
    pub wall_thickness: f64,
    /// Number of Roombas.
    pub roombas: usize,
    /// Roomba behaviour.
    pub roomba: RoombaConfig,
    /// Robot start pose.
    pub start: Pose2,
    /// Goal.
    pub goal: Vec2,
    /// Success radius (m).
    pub goal_radius: f64,
    /// Timeout (s).
    pub time_limit: f64,
    /// Roombas spawn with their centres in x ∈ [spawn_x.0, spawn_x.1].
    pub spawn_x: [f64; 2],
    /// No Roomba starts within this distance of the start or the goal (m).
    pub keep_out_radius: f64,
}

impl Default for ArenaConfig {
    fn default() -> Self {
        ArenaConfig {
            size: [8.2, 4.3],
            wall_thickness: 0.1,
            roombas: 11,
            roomba: RoombaConfig::default(),
            start: Pose2::new(0.6, 2.15, 0.0),
            goal: Vec2::new(7.6, 2.15),
            goal_radius: 0.5,
            time_limit: 60.0,
            spawn_x: [1.5, 6.7],
            keep_out_radius: 1.0,
        }
    }
}

impl ArenaConfig {
    /// The inner rectangle.
    pub fn bounds(&self) -> Aabb {
        Aabb::new(Vec2::ZERO, Vec2::new(self.size[0], self.size[1]))
    }

    /// The four walls around the inner rectangle.
    pub fn walls(&self) -> Vec<Aabb> {
        let [w, h] = self.size;
        let t = self.wall_thickness;
        vec![
            Aabb::new(Vec2::new(-t, -t), Vec2::new(w + t, 0.0)),
            Aabb::new(Vec2::new(-t, h), Vec2::new(w + t, h + t)),
            Aabb::new(Vec2::new(-t, 0.0), Vec2::new(0.0, h)),
            Aabb::new(Vec2::new(w, 0.0), Vec2::new(w + t, h)),
        ]
    }

    /// The global path from start to goal inside the walls.
    pub fn global_path(&self, cfg: &GlobalPlannerConfig) -> Result<Vec<Vec2>, SimError> {
        static_global_path(
            &self.walls(),
            &[],
            &[],
            self.start.position(),
            self.goal,
            cfg,
        )
    }

    /// The world for one trial, with Roombas placed and driven by `seed`, and the given
    /// global path (see [`ArenaConfig::global_path`]).
    pub fn instantiate(&self, seed: u64, global_path: &[Vec2]) -> Result<World, InvalidSetting> {
        let bounds = self.bounds();
        let spawn = Aabb::new(
            Vec2::new(self.spawn_x[0], 0.0),
            Vec2::new(self.spawn_x[1], self.size[1]),
        );
        let swarm = RoombaSwarm::new(
            self.roomba.clone(),
            bounds,
            spawn,
            self.roombas,
            &[self.start.position(), self.goal],
            self.keep_out_radius,
            seed,
        )?;
        Ok(World {
            name: "arena".into(),
            walls: self.walls(),
            wall_segments: vec![],
            field: ObstacleField::new(vec![], Some(swarm)),
            task: Task {
                start: self.start,
                goal: self.goal,
                goal_radius: self.goal_radius,
                time_limit: self.time_limit,
                global_path: global_path.to_vec(),
                clock_start_distance: 0.0,
                mapping: None,
            },
        })
    }
}
