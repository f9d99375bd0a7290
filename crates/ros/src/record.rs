//! Episode logs: one MCAP file per episode that Foxglove opens without plug-ins.
//!
//! A log is written for ROS 1 or ROS 2 ([`LogFormat`]), with the same channels, times and
//! metadata either way:
//!
//! - ROS 1 ([`McapRecorder::create`]): profile `ros1`, `ros1msg` schemas with full definitions
//!   and MD5 sums, `ros1` messages, which Foxglove, `mcap` tools and ROS's own libraries decode;
//! - ROS 2 ([`McapRecorder::create_with`] and [`LogFormat::Ros2`]): profile `ros2`, `ros2msg`
//!   schemas (full definitions, dependencies after `MSG: package/Type` separator lines, as
//!   rosbag2 writes them) named `package/msg/Type`, `cdr` messages: what `ros2 bag` and
//!   Foxglove read. The messages are the ROS 1 ones converted ([`lflh_msgs::ros2`]): no
//!   sequence numbers, the same stamps.
//!
//! | topic | type (ROS 1 · ROS 2) | rate |
//! |---|---|---|
//! | `/front/scan` | `sensor_msgs/LaserScan` · `sensor_msgs/msg/LaserScan` (frame `front_laser`) | every scan (50 Hz) |
//! | `/odometry/filtered` | `nav_msgs/Odometry` · `nav_msgs/msg/Odometry` (robot pose and velocity in `odom`) | every scan |
//! | `/tf` | `tf2_msgs/TFMessage` · `tf2_msgs/msg/TFMessage` (`odom` → `base_link`) | every scan |
//! | `/tf_static` | `tf2_msgs/TFMessage` · `tf2_msgs/msg/TFMessage` (`base_link` → `front_laser`) | once |
//! | `/cmd_vel` | `geometry_msgs/Twist` · `geometry_msgs/msg/Twist` | each control step (20 Hz) |
//! | `/obstacles` | `visualization_msgs/MarkerArray` · `visualization_msgs/msg/MarkerArray` (discs, ellipses, walls) | 10 Hz |
//! | `/global_path` | `nav_msgs/Path` · `nav_msgs/msg/Path` | once |
//! | `/goal` | `geometry_msgs/PoseStamped` · `geometry_msgs/msg/PoseStamped` | once |
//!
//! Log and header times are simulated seconds since the episode began. The outcome (suite,
//! world, trial, outcome, time, path length, clearance) is a metadata record named
//! `episode`. The file is written as `NAME.mcap.partial` and renamed to `NAME.mcap` only when
//! complete, so an interrupted run never leaves a log that looks whole.

use crate::convert::{header, odom_msg, path_msg, pose_msg, scan_msg, twist_msg};
use crate::msgs::ros2::{self, Ros2Msg};
use crate::msgs::{self, ColorRGBA, Marker, MarkerArray, RosMsg, TFMessage, Time};
use lflh_core::lidar::{LidarSpec, Scan, Scene};
use lflh_core::{RobotState, Twist};
use lflh_planners::Odometry;
use lflh_sim::episode::{EpisodeObserver, EpisodeResult, SimConfig};
use lflh_sim::suite::EpisodeRow;
use lflh_sim::world::World;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

const EPOCH: Time = Time { secs: 0, nsecs: 0 };

/// Which ROS an episode log is written for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LogFormat {
    /// ROS 1: profile `ros1`, `ros1msg` schemas, `ros1` messages.
    #[default]
    Ros1,
    /// ROS 2: profile `ros2`, `ros2msg` schemas, `cdr` messages (as rosbag2 writes).
    Ros2,
}

impl LogFormat {
    /// The MCAP profile: `ros1` or `ros2`.
    pub fn profile(self) -> &'static str {
        match self {
            LogFormat::Ros1 => "ros1",
            LogFormat::Ros2 => "ros2",
        }
    }

    /// The schemas' encoding: `ros1msg` or `ros2msg`.
    pub fn schema_encoding(self) -> &'static str {
        match self {
            LogFormat::Ros1 => "ros1msg",
            LogFormat::Ros2 => "ros2msg",
        }
    }

    /// The messages' encoding: `ros1` or `cdr`.
    pub fn message_encoding(self) -> &'static str {
        match self {
            LogFormat::Ros1 => "ros1",
            LogFormat::Ros2 => "cdr",
        }
    }
}

/// A ROS 1 message type the logs carry, with its ROS 2 counterpart (what it converts to).
trait Logged: RosMsg + Serialize + Sized {
    type Ros2: Ros2Msg + Serialize + From<Self>;
}

impl Logged for msgs::LaserScan {
    type Ros2 = ros2::LaserScan;
}
impl Logged for msgs::Odometry {
    type Ros2 = ros2::Odometry;
}
impl Logged for TFMessage {
    type Ros2 = ros2::TFMessage;
}
impl Logged for msgs::Twist {
    type Ros2 = msgs::Twist;
}
impl Logged for MarkerArray {
    type Ros2 = ros2::MarkerArray;
}
impl Logged for msgs::Path {
    type Ros2 = ros2::Path;
}
impl Logged for msgs::PoseStamped {
    type Ros2 = ros2::PoseStamped;
}

/// A channel's schema in one format: its name, definition and channel metadata.
struct ChannelSchema {
    name: String,
    definition: &'static str,
    metadata: BTreeMap<String, String>,
}

/// The schema of `M`'s channels in `format`: the ROS 1 type with its MD5 sum, or its ROS 2
/// counterpart.
fn schema<M: Logged>(format: LogFormat) -> ChannelSchema {
    match format {
        LogFormat::Ros1 => ChannelSchema {
            name: M::NAME.into(),
            definition: M::DEFINITION,
            metadata: BTreeMap::from([("md5sum".to_string(), M::MD5.to_string())]),
        },
        LogFormat::Ros2 => ChannelSchema {
            name: ros2::type_name::<M::Ros2>(),
            definition: <M::Ros2 as Ros2Msg>::DEFINITION,
            metadata: BTreeMap::new(),
        },
    }
}

/// `msg`'s bytes in `format`: ROS 1 serialised, or converted to ROS 2 and CDR-encoded.
fn encode<M: Logged>(format: LogFormat, msg: M) -> Vec<u8> {
    match format {
        LogFormat::Ros1 => msgs::to_bytes(&msg),
        LogFormat::Ros2 => {
            let m: M::Ros2 = msg.into();
            ros2::to_cdr(&m)
        }
    }
}

/// Writes one episode's MCAP log.
pub struct McapRecorder {
    writer: Option<mcap::Writer<BufWriter<File>>>,
    partial: PathBuf,
    path: PathBuf,
    format: LogFormat,
    channels: BTreeMap<&'static str, u16>,
    seq: u32,
    lidar: LidarSpec,
    dt: f64,
    control_period: f64,
    started: bool,
    last_cmd: Option<(f64, Twist)>,
    next_obstacles: f64,
    scene: Scene,
    error: Option<String>,
}

const TOPICS: [&str; 8] = [
    "/front/scan",
    "/odometry/filtered",
    "/tf",
    "/tf_static",
    "/cmd_vel",
    "/obstacles",
    "/global_path",
    "/goal",
];

impl McapRecorder {
    /// A recorder that will write a ROS 1 log at `path` (through `path.partial` until
    /// complete) of episodes simulated with `sim` (its LiDAR, physics step and control rate).
    pub fn create(path: &Path, sim: &SimConfig) -> Result<McapRecorder, crate::RosError> {
        Self::create_with(path, sim, LogFormat::Ros1)
    }

    /// [`McapRecorder::create`] for a log in `format` (ROS 1 or ROS 2).
    pub fn create_with(
        path: &Path,
        sim: &SimConfig,
        format: LogFormat,
    ) -> Result<McapRecorder, crate::RosError> {
        Self::open(path, sim, format).map_err(crate::RosError::Log)
    }

    /// The format this recorder writes.
    pub fn format(&self) -> LogFormat {
        self.format
    }

    fn open(path: &Path, sim: &SimConfig, format: LogFormat) -> Result<McapRecorder, String> {
        let partial = path.with_extension("mcap.partial");
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d).map_err(|e| format!("{}: {e}", d.display()))?;
        }
        let file = File::create(&partial).map_err(|e| format!("{}: {e}", partial.display()))?;
        let opts = mcap::WriteOptions::new()
            .profile(format.profile())
            .library(concat!("dyna-lflh ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd));
        let mut w = opts
            .create(BufWriter::new(file))
            .map_err(|e| format!("{}: {e}", partial.display()))?;
        let mut channels = BTreeMap::new();
        let kinds: [(&str, ChannelSchema); 8] = [
            (TOPICS[0], schema::<msgs::LaserScan>(format)),
            (TOPICS[1], schema::<msgs::Odometry>(format)),
            (TOPICS[2], schema::<TFMessage>(format)),
            (TOPICS[3], schema::<TFMessage>(format)),
            (TOPICS[4], schema::<msgs::Twist>(format)),
            (TOPICS[5], schema::<MarkerArray>(format)),
            (TOPICS[6], schema::<msgs::Path>(format)),
            (TOPICS[7], schema::<msgs::PoseStamped>(format)),
        ];
        for (topic, s) in kinds {
            let err = |e: mcap::McapError| format!("{}: {e}", partial.display());
            let sid = w
                .add_schema(&s.name, format.schema_encoding(), s.definition.as_bytes())
                .map_err(err)?;
            let cid = w
                .add_channel(sid, topic, format.message_encoding(), &s.metadata)
                .map_err(err)?;
            channels.insert(topic, cid);
        }
        Ok(McapRecorder {
            writer: Some(w),
            partial,
            path: path.to_path_buf(),
            format,
            channels,
            seq: 0,
            lidar: sim.lidar.clone(),
            dt: sim.dt,
            control_period: 1.0 / sim.control_rate_hz,
            started: false,
            last_cmd: None,
            next_obstacles: 0.0,
            scene: Scene::default(),
            error: None,
        })
    }

    /// Logs `msg` on `topic` at `t` (simulated seconds), in the recorder's format.
    fn write<M: Logged>(&mut self, topic: &'static str, t: f64, msg: M) {
        let (Some(w), None) = (self.writer.as_mut(), &self.error) else {
            return;
        };
        let ns = (t.max(0.0) * 1e9).round() as u64;
        self.seq += 1;
        let h = mcap::records::MessageHeader {
            channel_id: self.channels[topic],
            sequence: self.seq,
            log_time: ns,
            publish_time: ns,
        };
        if let Err(e) = w.write_to_known_channel(&h, &encode(self.format, msg)) {
            self.error = Some(format!("{}: {e}", self.partial.display()));
        }
    }

    fn start(&mut self, world: &World) {
        self.started = true;
        let path = path_msg(&world.task.global_path, header(EPOCH, 0.0, "odom"));
        self.write("/global_path", 0.0, path);
        let g = world.task.goal;
        let goal = msgs::PoseStamped {
            header: header(EPOCH, 0.0, "odom"),
            pose: pose_msg(&lflh_core::Pose2::new(g.x, g.y, 0.0)),
        };
        self.write("/goal", 0.0, goal);
        let tf = TFMessage {
            transforms: vec![msgs::TransformStamped {
                header: header(EPOCH, 0.0, "base_link"),
                child_frame_id: "front_laser".into(),
                transform: msgs::Transform {
                    translation: msgs::Vector3 {
                        x: self.lidar.mount_x,
                        y: self.lidar.mount_y,
                        z: 0.0,
                    },
                    rotation: msgs::Quaternion::from_yaw(0.0),
                },
            }],
        };
        self.write("/tf_static", 0.0, tf);
    }

    fn obstacles(&mut self, t: f64, world: &World) {
        let m = obstacle_markers(world, header(EPOCH, t, "odom"), &mut self.scene);
        self.write("/obstacles", t, m);
    }
}

/// The obstacles and walls of `world` now, as markers stamped with `header` (a DELETEALL
/// first, so a viewer shows only the current set); `scene` is scratch space.
pub fn obstacle_markers(world: &World, header: msgs::Header, scene: &mut Scene) -> MarkerArray {
    world.fill_scene(scene);
    let h = header;
    let mut markers = vec![Marker {
        header: h.clone(),
        action: Marker::DELETEALL,
        ..Default::default()
    }];
    let red = ColorRGBA {
        r: 0.9,
        g: 0.2,
        b: 0.2,
        a: 0.8,
    };
    let grey = ColorRGBA {
        r: 0.5,
        g: 0.5,
        b: 0.5,
        a: 1.0,
    };
    let mut id = 0;
    let mut add = |kind: i32,
                   ns: &str,
                   x: f64,
                   y: f64,
                   sx: f64,
                   sy: f64,
                   color: ColorRGBA,
                   points: Vec<msgs::Point>| {
        id += 1;
        markers.push(Marker {
            header: h.clone(),
            ns: ns.into(),
            id,
            kind,
            action: Marker::ADD,
            pose: pose_msg(&lflh_core::Pose2::new(x, y, 0.0)),
            scale: msgs::Vector3 {
                x: sx,
                y: sy,
                z: if kind == Marker::LINE_LIST { 0.0 } else { 0.5 },
            },
            color,
            points,
            ..Default::default()
        });
    };
    for c in &scene.circles {
        add(
            Marker::CYLINDER,
            "obstacles",
            c.center.x,
            c.center.y,
            2.0 * c.radius,
            2.0 * c.radius,
            red,
            vec![],
        );
    }
    for e in &scene.ellipses {
        add(
            Marker::CYLINDER,
            "obstacles",
            e.center.x,
            e.center.y,
            2.0 * e.semi_axes.x,
            2.0 * e.semi_axes.y,
            red,
            vec![],
        );
    }
    for b in &scene.boxes {
        let c = (b.min + b.max) * 0.5;
        let s = b.max - b.min;
        add(Marker::CUBE, "walls", c.x, c.y, s.x, s.y, grey, vec![]);
    }
    if !scene.segments.is_empty() {
        let pts = scene
            .segments
            .iter()
            .flat_map(|s| [s.a, s.b])
            .map(|p| msgs::Point {
                x: p.x,
                y: p.y,
                z: 0.0,
            })
            .collect();
        add(Marker::LINE_LIST, "walls", 0.0, 0.0, 0.05, 0.0, grey, pts);
    }
    MarkerArray { markers }
}

impl EpisodeObserver for McapRecorder {
    fn on_step(&mut self, time: f64, _robot: &RobotState, world: &World, cmd: Twist) {
        if !self.started {
            self.start(world);
        }
        // The command in force over the step that just ended was chosen at its start.
        let t_cmd = time - self.dt;
        let due = match self.last_cmd {
            None => true,
            Some((t, c)) => c != cmd || t_cmd - t >= self.control_period - 1e-9,
        };
        if due {
            self.last_cmd = Some((t_cmd.max(0.0), cmd));
            self.write("/cmd_vel", t_cmd, twist_msg(cmd));
        }
        if time >= self.next_obstacles - 1e-9 {
            self.next_obstacles += 0.1;
            self.obstacles(time, world);
        }
    }

    fn on_scan(&mut self, scan: &Scan, robot: &RobotState) {
        let t = scan.stamp;
        let m = scan_msg(
            scan,
            self.lidar.angle_max,
            header(EPOCH, t, "front_laser"),
            self.lidar.rate_hz,
        );
        self.write("/front/scan", t, m);
        let odom = Odometry {
            pose: robot.pose,
            twist: robot.twist,
        };
        let om = odom_msg(&odom, header(EPOCH, t, "odom"), "base_link");
        self.write("/odometry/filtered", t, om);
        let tf = TFMessage {
            transforms: vec![msgs::TransformStamped {
                header: header(EPOCH, t, "odom"),
                child_frame_id: "base_link".into(),
                transform: msgs::Transform {
                    translation: msgs::Vector3 {
                        x: robot.pose.x,
                        y: robot.pose.y,
                        z: 0.0,
                    },
                    rotation: msgs::Quaternion::from_yaw(robot.pose.yaw),
                },
            }],
        };
        self.write("/tf", t, tf);
    }

    fn finish(
        &mut self,
        row: &EpisodeRow,
        result: &EpisodeResult,
    ) -> Result<(), lflh_sim::SimError> {
        self.complete(row, result)
            .map_err(lflh_sim::SimError::Observer)
    }
}

impl McapRecorder {
    /// Writes the episode's metadata, closes the log and renames it into place.
    fn complete(&mut self, row: &EpisodeRow, result: &EpisodeResult) -> Result<(), String> {
        let mut w = self.writer.take().ok_or("recording already finished")?;
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        let mut meta = BTreeMap::new();
        meta.insert("suite".into(), row.suite.clone());
        meta.insert("world".into(), row.world.clone());
        meta.insert("trial".into(), row.trial.to_string());
        meta.insert("outcome".into(), result.outcome.name().into());
        if let Some(c) = result.contact {
            meta.insert("contact".into(), c.name().into());
        }
        meta.insert("time_s".into(), format!("{:.2}", result.time));
        meta.insert("path_length_m".into(), format!("{:.3}", result.path_length));
        meta.insert(
            "min_clearance_m".into(),
            format!("{:.4}", result.min_clearance),
        );
        let err = |e: mcap::McapError| format!("{}: {e}", self.partial.display());
        w.write_metadata(&mcap::records::Metadata {
            name: "episode".into(),
            metadata: meta,
        })
        .map_err(err)?;
        w.finish().map_err(err)?;
        w.into_inner()
            .into_inner()
            .map_err(|e| format!("{}: {e}", self.partial.display()))?
            .sync_all()
            .map_err(|e| format!("{}: {e}", self.partial.display()))?;
        std::fs::rename(&self.partial, &self.path)
            .map_err(|e| format!("{} → {}: {e}", self.partial.display(), self.path.display()))
    }
}
