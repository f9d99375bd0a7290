//! The planar transform tree a ground robot's node needs: the latest transform of every
//! frame to its parent, from `/tf` and `/tf_static`, and the pose of one frame in another
//! through their common ancestor.
//!
//! Only the ground-plane part of a transform is kept (x, y and the yaw of its rotation; z,
//! roll and pitch are dropped): the planners are planar, and a LiDAR tilted off the ground
//! plane is outside what they were trained on. Transforms are not interpolated in time: the
//! newest transform of each frame is used, as a local planner at 20 Hz can afford for
//! the slowly changing `map` → `odom` correction and the fixed mounting of its LiDAR.

use lflh_core::Pose2;
use lflh_msgs::ros2::{TFMessage, TransformStamped};
use lflh_ros::RosError;
use std::collections::BTreeMap;

/// Most frames kept (a robot has tens; the bound keeps a misbehaving publisher from growing
/// the tree without end).
pub const MAX_FRAMES: usize = 10_000;

/// Latest planar transform of each frame to its parent.
#[derive(Debug, Clone, Default)]
pub struct TfTree {
    /// child → (parent, pose of the child in the parent).
    edges: BTreeMap<String, (String, Pose2)>,
    generation: u64,
}

/// The planar pose `a ∘ b` (`b` expressed in `a`'s frame, then `a` in its parent).
pub fn compose(a: Pose2, b: Pose2) -> Pose2 {
    let (c, s) = (a.yaw.cos(), a.yaw.sin());
    Pose2::new(
        a.x + c * b.x - s * b.y,
        a.y + s * b.x + c * b.y,
        lflh_core::wrap_angle(a.yaw + b.yaw),
    )
}

/// The inverse of a planar pose.
pub fn invert(a: Pose2) -> Pose2 {
    let (c, s) = (a.yaw.cos(), a.yaw.sin());
    Pose2::new(
        -(c * a.x + s * a.y),
        s * a.x - c * a.y,
        lflh_core::wrap_angle(-a.yaw),
    )
}

fn strip(frame: &str) -> &str {
    frame.strip_prefix('/').unwrap_or(frame)
}

impl TfTree {
    /// An empty tree.
    pub fn new() -> TfTree {
        TfTree::default()
    }

    /// Counts changes, so a user can tell whether a transform it derived is out of date.
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// Takes one transform; `Err` says why it was refused (a non-finite value, a rotation
    /// that is not one, a frame its own parent, a full tree).
    pub fn insert(&mut self, t: &TransformStamped) -> Result<(), RosError> {
        let parent = strip(&t.header.frame_id);
        let child = strip(&t.child_frame_id);
        if parent.is_empty() || child.is_empty() || parent == child {
            return Err(RosError::Message(format!(
                "transform `{}` → `{}` does not join two named frames",
                t.header.frame_id, t.child_frame_id
            )));
        }
        let tr = t.transform.translation;
        let Some(yaw) = t.transform.rotation.unit_yaw() else {
            return Err(RosError::Message(format!(
                "transform `{parent}` → `{child}` has a rotation that is not one"
            )));
        };
        let pose = Pose2::new(tr.x, tr.y, yaw);
        if !pose.is_finite() {
            return Err(RosError::Message(format!(
                "transform `{parent}` → `{child}` has non-finite values"
            )));
        }
        if !self.edges.contains_key(child) && self.edges.len() >= MAX_FRAMES {
            return Err(RosError::Message(format!(
                "more than {MAX_FRAMES} frames; `{child}` dropped"
            )));
        }
        let new = (parent.to_string(), pose);
        if self.edges.get(child) != Some(&new) {
            self.edges.insert(child.to_string(), new);
            self.generation += 1;
        }
        Ok(())
    }

    /// Takes every transform of a message; the refused ones' reasons.
    pub fn insert_all(&mut self, m: &TFMessage) -> Vec<String> {
        m.transforms
            .iter()
            .filter_map(|t| self.insert(t).err().map(|e| e.to_string()))
            .collect()
    }

    /// `frame`'s ancestors with its pose in each, itself first (pose identity).
    fn chain(&self, frame: &str) -> Vec<(String, Pose2)> {
        let mut out = vec![(frame.to_string(), Pose2::new(0.0, 0.0, 0.0))];
        let mut cur = frame.to_string();
        let mut pose = Pose2::new(0.0, 0.0, 0.0);
        // A loop in the tree (a publisher's mistake) ends the walk at the tree's size.
        for _ in 0..=self.edges.len() {
            let Some((parent, p)) = self.edges.get(&cur) else {
                break;
            };
            pose = compose(*p, pose);
            out.push((parent.clone(), pose));
            cur = parent.clone();
        }
        out
    }

    /// The pose of `source` in `target`'s frame (so a point `q` of `source` is
    /// `compose(pose, q)` in `target`), if the two frames are joined.
    pub fn lookup(&self, target: &str, source: &str) -> Option<Pose2> {
        let (target, source) = (strip(target), strip(source));
        if target == source {
            return Some(Pose2::new(0.0, 0.0, 0.0));
        }
        let up = self.chain(source);
        let down = self.chain(target);
        for (frame, in_frame) in &up {
            if let Some((_, target_in_frame)) = down.iter().find(|(f, _)| f == frame) {
                return Some(compose(invert(*target_in_frame), *in_frame));
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lflh_msgs::ros2::Header;
    use lflh_msgs::{Quaternion, Transform, Vector3};

    fn tf(parent: &str, child: &str, x: f64, y: f64, yaw: f64) -> TransformStamped {
        TransformStamped {
            header: Header {
                frame_id: parent.into(),
                ..Default::default()
            },
            child_frame_id: child.into(),
            transform: Transform {
                translation: Vector3 { x, y, z: 0.3 },
                rotation: Quaternion::from_yaw(yaw),
            },
        }
    }

    /// A point of `frame` in the world, by walking its chain explicitly with rotation
    /// matrices (the independent truth for the lookups).
    fn to_world(edges: &[(&str, &str, f64, f64, f64)], frame: &str, p: (f64, f64)) -> (f64, f64) {
        let mut cur = frame;
        let mut p = p;
        while let Some(&(parent, _, x, y, yaw)) = edges.iter().find(|e| e.1 == cur) {
            let (c, s) = (yaw.cos(), yaw.sin());
            p = (x + c * p.0 - s * p.1, y + s * p.0 + c * p.1);
            cur = parent;
        }
        p
    }

    #[test]
    fn lookups_move_points_as_the_chain_of_rotations_does() {
        let edges = [
            ("map", "odom", 1.5, -2.0, 0.7),
            ("odom", "base_link", 3.0, 1.0, -2.2),
            ("base_link", "laser", 0.2, 0.05, 3.0),
            ("map", "dock", -4.0, 2.0, 1.1),
        ];
        let mut t = TfTree::new();
        for e in edges {
            t.insert(&tf(e.0, e.1, e.2, e.3, e.4)).unwrap();
        }
        let q = (0.7, -1.3);
        for (target, source) in [
            ("odom", "laser"),
            ("map", "laser"),
            ("laser", "map"),
            ("dock", "laser"),
            ("base_link", "dock"),
            ("laser", "laser"),
        ] {
            let pose = t.lookup(target, source).unwrap();
            let got = compose(pose, Pose2::new(q.0, q.1, 0.0));
            // Truth: the point into the world from `source`, and the result from `target`.
            let w = to_world(&edges, source, q);
            let w2 = to_world(&edges, target, (got.x, got.y));
            assert!(
                (w.0 - w2.0).abs() < 1e-9 && (w.1 - w2.1).abs() < 1e-9,
                "{target} <- {source}: {w:?} vs {w2:?}"
            );
        }
        assert!(t.lookup("odom", "elsewhere").is_none());
    }

    #[test]
    fn bad_transforms_are_refused_and_loops_end() {
        let mut t = TfTree::new();
        assert!(t.insert(&tf("a", "a", 0.0, 0.0, 0.0)).is_err());
        assert!(t.insert(&tf("a", "b", f64::NAN, 0.0, 0.0)).is_err());
        let mut bad = tf("a", "b", 0.0, 0.0, 0.0);
        bad.transform.rotation = Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 0.0,
        };
        assert!(t.insert(&bad).is_err());
        t.insert(&tf("a", "b", 1.0, 0.0, 0.0)).unwrap();
        t.insert(&tf("b", "a", 1.0, 0.0, 0.0)).unwrap();
        assert!(t.lookup("c", "a").is_none());
        let g = t.generation();
        t.insert(&tf("b", "a", 1.0, 0.0, 0.0)).unwrap();
        assert_eq!(t.generation(), g, "an unchanged transform is no change");
    }
}
