//! A world ready to simulate: static walls, moving obstacles, and the navigation task.

use crate::episode::Contact;
use crate::error::SimError;
use lflh_core::field::ObstacleField;
use lflh_core::{Aabb, Circle, OrientedRect, Pose2, Scene, Segment, Vec2};
use lflh_planners::global::{GlobalPlannerConfig, MAX_GRID_CELLS, StaticMap, grid_cells, plan};
use serde::{Deserialize, Serialize};

/// What the robot must do.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Task {
    /// Start pose (the robot starts at rest).
    pub start: Pose2,
    /// Goal position.
    pub goal: Vec2,
    /// Success when the robot's centre is within this distance of the goal (m).
    pub goal_radius: f64,
    /// Timeout (s).
    pub time_limit: f64,
    /// Global path on the static map, start to goal (the first path, where `mapping`
    /// re-plans it).
    pub global_path: Vec<Vec2>,
    /// The clock starts once the robot's centre is this far from the start (m; 0: at once).
    /// The episode's time and its timeout count from then, as the BARN harness counts
    /// them; a robot that never moves times out at `time_limit`.
    #[serde(default)]
    pub clock_start_distance: f64,
    /// Where the navigation stack knows no map in advance: the area of its LiDAR-built map,
    /// on which the global path is re-planned as the robot drives ([`crate::mapping`]).
    /// `None`: `global_path` holds for the whole episode.
    #[serde(default)]
    pub mapping: Option<MappingArea>,
}

/// The map a navigation stack builds from its LiDAR in a world it does not know
/// ([`Task::mapping`]): its area, and the global planner that plans on it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MappingArea {
    /// The mapped area.
    pub bounds: Aabb,
    /// The global planner (resolution, clearance, spacing).
    pub global: GlobalPlannerConfig,
    /// The robot's inscribed radius (the clearance tried when none wider gives a path).
    pub inscribed: f64,
    /// Returns farther than this from the LiDAR mark nothing (m; the global costmap's
    /// `obstacle_range`).
    pub obstacle_range: f64,
}

/// Difficulty bin of a benchmark world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Tier {
    /// DynaBARN worlds 0–19.
    Easy,
    /// DynaBARN worlds 20–39.
    Medium,
    /// DynaBARN worlds 40–59.
    Hard,
    /// Anything not binned (arena trials, worlds outside 0–59).
    Other,
}

impl Tier {
    /// DynaBARN's bins: worlds 0–19 / 20–39 / 40–59.
    pub fn from_dynabarn_index(i: Option<usize>) -> Tier {
        match i {
            Some(0..=19) => Tier::Easy,
            Some(20..=39) => Tier::Medium,
            Some(40..=59) => Tier::Hard,
            _ => Tier::Other,
        }
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Tier::Easy => "easy",
            Tier::Medium => "medium",
            Tier::Hard => "hard",
            Tier::Other => "other",
        }
    }
}

/// A world instance for one episode.
#[derive(Debug, Clone)]
pub struct World {
    /// Name for reports (e.g. `world_12`).
    pub name: String,
    /// Solid axis-aligned walls.
    pub walls: Vec<Aabb>,
    /// Zero-thickness walls (rotated boxes are stored as their four edges).
    pub wall_segments: Vec<Segment>,
    /// Moving (and static) disc obstacles.
    pub field: ObstacleField,
    /// The task.
    pub task: Task,
}

impl World {
    /// The LiDAR scene at the current time: walls plus obstacles.
    pub fn fill_scene(&self, scene: &mut Scene) {
        scene.clear();
        scene.boxes.extend_from_slice(&self.walls);
        scene.segments.extend_from_slice(&self.wall_segments);
        self.field.add_to_scene(scene);
    }

    /// Signed clearance between a footprint and everything solid: the smallest surface
    /// distance, 0 or negative on contact.
    pub fn clearance(&self, footprint: &OrientedRect) -> f64 {
        let mut c = f64::INFINITY;
        for o in self.field.circles() {
            c = c.min(footprint.clearance_to_circle(o));
        }
        // Walls are far most of the time; a cheap bound skips the exact polygon test.
        let reach = footprint.half_x.hypot(footprint.half_y);
        for w in &self.walls {
            let bound = w.distance_to_point(footprint.pose.position()) - reach;
            if bound < c {
                c = c.min(footprint.clearance_to_aabb(w));
            }
        }
        for s in &self.wall_segments {
            let bound = s.distance_to_point(footprint.pose.position()) - reach;
            if bound < c {
                c = c.min(footprint.clearance_to_segment(s));
            }
        }
        c
    }

    /// The disc obstacle nearest `footprint`: its index in the field's circles and its
    /// clearance; `None` when there are none.
    pub fn nearest_disc(&self, footprint: &OrientedRect) -> Option<(usize, f64)> {
        self.field
            .circles()
            .iter()
            .map(|o| footprint.clearance_to_circle(o))
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// What the footprint is closest to (what it touches, in a collision): a wall, or one of
    /// the disc obstacles. A tie goes to the obstacle.
    pub fn contact(&self, footprint: &OrientedRect) -> Contact {
        let obstacle = self
            .nearest_disc(footprint)
            .map_or(f64::INFINITY, |(_, c)| c);
        let wall = self
            .walls
            .iter()
            .map(|w| footprint.clearance_to_aabb(w))
            .chain(
                self.wall_segments
                    .iter()
                    .map(|s| footprint.clearance_to_segment(s)),
            )
            .fold(f64::INFINITY, f64::min);
        if wall < obstacle {
            Contact::Wall
        } else {
            Contact::Obstacle
        }
    }
}

/// A straight global path from `a` to `b` with points every `spacing` metres (what a grid
/// planner returns on an empty static map), both ends included.
pub fn straight_path(a: Vec2, b: Vec2, spacing: f64) -> Vec<Vec2> {
    let n = ((b - a).norm() / spacing).ceil().max(1.0) as usize;
    (0..=n)
        .map(|i| a + (b - a) * (i as f64 / n as f64))
        .collect()
}

/// The global path on a world's static map (walls and static discs), start to goal, as the
/// navigation stack's global planner would compute it before the robot sets off. The map
/// spans the walls, start and goal with a 1 m margin.
pub fn static_global_path(
    walls: &[Aabb],
    segments: &[Segment],
    static_discs: &[Circle],
    start: Vec2,
    goal: Vec2,
    cfg: &GlobalPlannerConfig,
) -> Result<Vec<Vec2>, SimError> {
    let mut lo = Vec2::new(start.x.min(goal.x), start.y.min(goal.y));
    let mut hi = Vec2::new(start.x.max(goal.x), start.y.max(goal.y));
    let pts = walls
        .iter()
        .flat_map(|w| [w.min, w.max])
        .chain(segments.iter().flat_map(|s| [s.a, s.b]));
    for p in pts {
        lo = Vec2::new(lo.x.min(p.x), lo.y.min(p.y));
        hi = Vec2::new(hi.x.max(p.x), hi.y.max(p.y));
    }
    let margin = Vec2::new(1.0, 1.0);
    let bounds = Aabb::new(lo - margin, hi + margin);
    let cells = grid_cells(bounds, cfg.resolution);
    if !(cells.is_finite() && cells <= MAX_GRID_CELLS) {
        return Err(SimError::MapTooLarge(format!(
            "the static map spans {:.0} × {:.0} m: {cells:.3e} cells at global_planner.resolution {} m, over the limit of {MAX_GRID_CELLS:.0} (walls, start and goal too far apart)",
            bounds.max.x - bounds.min.x,
            bounds.max.y - bounds.min.y,
            cfg.resolution
        )));
    }
    let map = StaticMap {
        boxes: walls.to_vec(),
        segments: segments.to_vec(),
        circles: static_discs.to_vec(),
    };
    plan(&map, bounds, start, goal, cfg).ok_or(SimError::NoGlobalPath {
        from: start,
        to: goal,
    })
}
