//! Import: a robot log (ROS 1 bag, ROS 2 MCAP, or CSV) to a 50 Hz [`Recording`].
//!
//! 1. The format is decided by the file's first bytes (the extension only helps the error
//!    message when they are wrong).
//! 2. The odometry topic (`nav_msgs/Odometry`) and the command topic (`geometry_msgs/Twist` or
//!    `TwistStamped`) are decoded; every other topic is only counted.
//! 3. Each stream is checked: no NaN, stamps strictly increasing, no gap longer than
//!    [`ImportConfig::max_gap_s`]. Problems name the topic and the time.
//! 4. Odometry is interpolated linearly (yaw along the shorter way round) onto a 50 Hz grid
//!    over the time both topics cover; the command is the latest one sent (a robot holds its
//!    command until the next arrives). A grid time inside a gap of either stream is never
//!    filled in: by default a gap is an error, and with `allow_gaps` the samples there are
//!    left out, so the recording has a jump in `t` that windows are never cut across.

use crate::error::{Error, Result};
use crate::msgs::{DecodeError, Encoding, decode_odometry, decode_twist, decode_twist_stamped};
use lflh_core::recording::{DT, RATE_HZ, Recording, Sample};
use lflh_core::{Pose2, Twist, wrap_angle};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

/// Which clock orders the messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum TimeSource {
    /// The messages' own header stamps where they have one (odometry, `TwistStamped`), the
    /// time the log received them otherwise (`Twist`). Best for interpolation: stamps carry no
    /// transport jitter.
    #[default]
    Header,
    /// The time the log received each message, for every topic: one clock for all, whatever
    /// the robot's stamps say.
    Log,
}

/// Parameters of import.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImportConfig {
    /// Odometry topic (`nav_msgs/Odometry`).
    pub odom_topic: String,
    /// Command topic (`geometry_msgs/Twist` or `geometry_msgs/TwistStamped`).
    pub cmd_topic: String,
    /// Longest time between two messages of a topic that is still bridged by interpolation
    /// (odometry) or by holding the last command (s).
    pub max_gap_s: f64,
    /// Keep going past longer gaps: the recording then has a jump in time there.
    pub allow_gaps: bool,
    /// Which clock to use.
    pub time_source: TimeSource,
    /// With `time_source = "header"` and an unstamped command topic, the largest accepted
    /// median difference between the odometry's header stamps and the log's receive times (s);
    /// beyond it the two clocks cannot be mixed.
    pub max_clock_offset_s: f64,
}

impl Default for ImportConfig {
    fn default() -> Self {
        ImportConfig {
            odom_topic: "/odometry/filtered".into(),
            cmd_topic: "/cmd_vel".into(),
            max_gap_s: 0.2,
            allow_gaps: false,
            time_source: TimeSource::Header,
            max_clock_offset_s: 0.5,
        }
    }
}

impl ImportConfig {
    /// Checks the values.
    pub fn validate(&self) -> std::result::Result<(), lflh_core::InvalidSetting> {
        if !(self.max_gap_s >= DT && self.max_gap_s.is_finite()) {
            return Err(format!(
                "max_gap_s must be at least one 50 Hz step, 0.02 s (got {})",
                self.max_gap_s
            )
            .into());
        }
        if self.max_clock_offset_s.is_nan() || self.max_clock_offset_s <= 0.0 {
            return Err(format!(
                "max_clock_offset_s must be positive (got {})",
                self.max_clock_offset_s
            )
            .into());
        }
        if self.odom_topic.is_empty() || self.cmd_topic.is_empty() {
            return Err("the topic names must not be empty".into());
        }
        Ok(())
    }
}

/// The kinds of file import reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// ROS 1 bag (format 2.0).
    Ros1Bag,
    /// MCAP (ROS 2's default storage; also holds ROS 1 messages).
    Mcap,
    /// CSV in the canonical layout.
    Csv,
}

impl Format {
    /// A name for messages.
    pub fn name(&self) -> &'static str {
        match self {
            Format::Ros1Bag => "ROS 1 bag",
            Format::Mcap => "MCAP",
            Format::Csv => "CSV recording",
        }
    }
}

const BAG_MAGIC: &[u8] = b"#ROSBAG V2.0\n";
const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// Decides the format of `path` by its content. A ROS 2 bag directory resolves to the MCAP
/// file inside it. Returns the file to read and its format.
pub fn detect_format(path: &Path) -> Result<(PathBuf, Format)> {
    if path.is_dir() {
        let mut mcaps = Vec::new();
        let mut db3 = false;
        for e in std::fs::read_dir(path).map_err(|e| Error::io(path, e))? {
            let p = e.map_err(|e| Error::io(path, e))?.path();
            match p.extension().and_then(|x| x.to_str()) {
                Some("mcap") => mcaps.push(p),
                Some("db3") => db3 = true,
                _ => {}
            }
        }
        mcaps.sort();
        return match (mcaps.len(), db3) {
            (1, _) => Ok((mcaps.remove(0), Format::Mcap)),
            (0, true) => Err(Error::invalid(
                path,
                "a ROS 2 bag in SQLite storage (.db3) is not supported; convert it to MCAP \
                 with `ros2 bag convert` (storage_id: mcap)",
            )),
            (0, false) => Err(Error::invalid(
                path,
                "a directory without an .mcap file; give a .bag, .mcap or .csv file",
            )),
            (n, _) => Err(Error::invalid(
                path,
                format!("a directory with {n} .mcap files; give one of them"),
            )),
        };
    }
    let mut head = [0u8; 64];
    let n = {
        use std::io::Read;
        let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        let mut n = 0;
        loop {
            let k = f.read(&mut head[n..]).map_err(|e| Error::io(path, e))?;
            if k == 0 || n + k == head.len() {
                break n + k;
            }
            n += k;
        }
    };
    let head = &head[..n];
    let ext = path
        .extension()
        .and_then(|x| x.to_str())
        .map(str::to_ascii_lowercase);
    if head.starts_with(BAG_MAGIC) {
        return Ok((path.to_path_buf(), Format::Ros1Bag));
    }
    if head.starts_with(b"#ROSBAG V") {
        let line = String::from_utf8_lossy(head.split(|&b| b == b'\n').next().unwrap_or(head));
        return Err(Error::invalid(
            path,
            format!("`{line}` is not supported (only bag format 2.0); `rosbag fix` upgrades it"),
        ));
    }
    if head.starts_with(MCAP_MAGIC) {
        return Ok((path.to_path_buf(), Format::Mcap));
    }
    if head.starts_with(b"SQLite format 3\0") {
        return Err(Error::invalid(
            path,
            "a ROS 2 bag in SQLite storage (.db3) is not supported; convert it to MCAP with \
             `ros2 bag convert` (storage_id: mcap)",
        ));
    }
    let text = String::from_utf8_lossy(head);
    let text = text.trim_start_matches('\u{feff}');
    if text.starts_with(crate::csv::HEADER) || ext.as_deref() == Some("csv") {
        return Ok((path.to_path_buf(), Format::Csv));
    }
    if n == 0 {
        return Err(Error::invalid(path, "the file is empty"));
    }
    Err(Error::invalid(
        path,
        match ext.as_deref() {
            Some("bag") => "named .bag but does not start with `#ROSBAG V2.0` (damaged?)".into(),
            Some("mcap") => "named .mcap but does not start with the MCAP magic (damaged?)".into(),
            _ => format!(
                "unknown format: not a ROS 1 bag, an MCAP file, or a CSV recording starting \
                 with `{}`",
                crate::csv::HEADER
            ),
        },
    ))
}

/// One decoded odometry message.
#[derive(Debug, Clone, Copy)]
pub(crate) struct OdomRaw {
    pub log_ns: i64,
    pub stamp_ns: Option<i64>,
    pub pose: Pose2,
    pub vel: Twist,
    pub bad_orientation: bool,
}

/// One decoded command.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CmdRaw {
    pub log_ns: i64,
    pub stamp_ns: Option<i64>,
    pub cmd: Twist,
}

/// A topic as the log lists it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    /// Message type.
    pub datatype: String,
    /// Number of messages.
    pub count: u64,
}

/// Collects the two wanted streams from a log's messages, in the order they come.
pub(crate) struct Collector<'a> {
    cfg: &'a ImportConfig,
    path: &'a Path,
    pub topics: BTreeMap<String, TopicInfo>,
    pub odom: Vec<OdomRaw>,
    pub cmd: Vec<CmdRaw>,
    pub odom_type: String,
    pub cmd_type: String,
    pub frames: Option<(String, String)>,
}

/// `pkg/msg/Name` (ROS 2) and `pkg/Name` (ROS 1) name the same type.
fn normalise_type(t: &str) -> String {
    t.replacen("/msg/", "/", 1)
}

impl<'a> Collector<'a> {
    pub fn new(cfg: &'a ImportConfig, path: &'a Path) -> Self {
        Collector {
            cfg,
            path,
            topics: BTreeMap::new(),
            odom: Vec::new(),
            cmd: Vec::new(),
            odom_type: String::new(),
            cmd_type: String::new(),
            frames: None,
        }
    }

    /// Notes a topic even if it has no messages (so "missing topic" lists it).
    pub fn topic(&mut self, topic: &str, datatype: &str) {
        self.topics
            .entry(topic.to_string())
            .or_insert_with(|| TopicInfo {
                datatype: datatype.to_string(),
                count: 0,
            });
    }

    pub fn wants(&self, topic: &str) -> bool {
        topic == self.cfg.odom_topic || topic == self.cfg.cmd_topic
    }

    /// Takes one message. `encoding` is `None` for a wire format this crate cannot decode.
    pub fn message(
        &mut self,
        topic: &str,
        datatype: &str,
        encoding: std::result::Result<Encoding, String>,
        log_ns: i64,
        data: &[u8],
    ) -> Result<()> {
        self.topic(topic, datatype);
        let info = self.topics.get_mut(topic).expect("just inserted");
        info.count += 1;
        let index = info.count;
        if !self.wants(topic) {
            return Ok(());
        }
        let ty = normalise_type(datatype);
        let at = |e: &dyn fmt::Display| {
            Error::invalid(
                self.path,
                format!(
                    "topic {topic}, message {index} (log time {}): cannot decode {datatype}: {e}",
                    fmt_stamp(log_ns)
                ),
            )
        };
        let enc = encoding.map_err(|e| at(&e))?;
        if topic == self.cfg.odom_topic {
            if ty != "nav_msgs/Odometry" {
                return Err(Error::invalid(
                    self.path,
                    format!(
                        "odometry topic {topic} has type {datatype}, expected nav_msgs/Odometry \
                         (choose another with --odom-topic)"
                    ),
                ));
            }
            let m = decode_odometry(enc, data).map_err(|e: DecodeError| at(&e))?;
            self.odom_type = datatype.to_string();
            if self.frames.is_none() {
                self.frames = Some((m.header.frame_id.clone(), m.child_frame_id.clone()));
            }
            let pose = &m.pose.pose;
            let yaw = pose.orientation.unit_yaw();
            let vel = &m.twist.twist;
            self.odom.push(OdomRaw {
                log_ns,
                stamp_ns: Some(m.header.stamp.to_nanos() as i64),
                pose: Pose2::new(pose.position.x, pose.position.y, yaw.unwrap_or(0.0)),
                vel: Twist::new(vel.linear.x, vel.angular.z),
                bad_orientation: yaw.is_none(),
            });
        } else {
            let stamped = match ty.as_str() {
                "geometry_msgs/Twist" => false,
                "geometry_msgs/TwistStamped" => true,
                _ => {
                    return Err(Error::invalid(
                        self.path,
                        format!(
                            "command topic {topic} has type {datatype}, expected \
                             geometry_msgs/Twist or geometry_msgs/TwistStamped (choose another \
                             with --cmd-topic)"
                        ),
                    ));
                }
            };
            let (stamp_ns, m) = if stamped {
                let m = decode_twist_stamped(enc, data).map_err(|e| at(&e))?;
                (Some(m.header.stamp.to_nanos() as i64), m.twist)
            } else {
                (None, decode_twist(enc, data).map_err(|e| at(&e))?)
            };
            self.cmd_type = datatype.to_string();
            self.cmd.push(CmdRaw {
                log_ns,
                stamp_ns,
                cmd: Twist::new(m.linear.x, m.angular.z),
            });
        }
        Ok(())
    }
}

/// An absolute stamp in seconds with nanoseconds.
fn fmt_stamp(ns: i64) -> String {
    format!(
        "{}{}.{:09} s",
        if ns < 0 { "-" } else { "" },
        ns.unsigned_abs() / 1_000_000_000,
        ns.unsigned_abs() % 1_000_000_000
    )
}

/// A stretch of a topic with no message for longer than the limit.
#[derive(Debug, Clone, PartialEq)]
pub struct Gap {
    /// The topic.
    pub topic: String,
    /// Last message before the gap, relative to the start of the odometry (s).
    pub from_s: f64,
    /// First message after it (s).
    pub to_s: f64,
}

impl fmt::Display for Gap {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: no message for {:.3} s, from t = {:.3} s to t = {:.3} s",
            self.topic,
            self.to_s - self.from_s,
            self.from_s,
            self.to_s
        )
    }
}

/// What an import found and did.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportReport {
    /// The file read.
    pub file: PathBuf,
    /// Its format.
    pub format: Format,
    /// Every topic of the log (for CSV: none).
    pub topics: BTreeMap<String, TopicInfo>,
    /// Odometry topic and type.
    pub odom: (String, String),
    /// Command topic and type.
    pub cmd: (String, String),
    /// Odometry frame and child frame, when the log has them.
    pub frames: Option<(String, String)>,
    /// Messages of each stream.
    pub odom_messages: usize,
    /// Messages of the command stream.
    pub cmd_messages: usize,
    /// The clock used.
    pub time_source: TimeSource,
    /// Absolute time of the recording's t = 0 (ns, on the chosen clock).
    pub start_ns: i64,
    /// Median of (log time − header stamp) over the odometry (s), when both exist.
    pub clock_offset_s: Option<f64>,
    /// Time with odometry but no command yet at the start, or the other way round (s).
    pub trimmed_start_s: f64,
    /// The same at the end (s).
    pub trimmed_end_s: f64,
    /// Gaps longer than the limit (only when they were allowed).
    pub gaps: Vec<Gap>,
    /// Median message interval of the odometry and of the commands (s).
    pub median_interval_s: (f64, f64),
}

impl fmt::Display for ImportReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "{} ({})", self.file.display(), self.format.name())?;
        if !self.topics.is_empty() {
            writeln!(f, "  topics:")?;
            for (name, t) in &self.topics {
                writeln!(f, "    {name:<32} {:>7} × {}", t.count, t.datatype)?;
            }
        }
        let (oi, ci) = self.median_interval_s;
        writeln!(
            f,
            "  odometry: {} ({}), {} messages, median interval {:.1} ms{}",
            self.odom.0,
            self.odom.1,
            self.odom_messages,
            oi * 1e3,
            self.frames
                .as_ref()
                .map(|(a, b)| format!(", frames {a} → {b}"))
                .unwrap_or_default()
        )?;
        writeln!(
            f,
            "  commands: {} ({}), {} messages, median interval {:.1} ms",
            self.cmd.0,
            self.cmd.1,
            self.cmd_messages,
            ci * 1e3
        )?;
        write!(
            f,
            "  clock: {}; t = 0 at {}",
            match self.time_source {
                TimeSource::Header => "header stamps (receive times for unstamped commands)",
                TimeSource::Log => "receive times",
            },
            fmt_stamp(self.start_ns)
        )?;
        if let Some(o) = self.clock_offset_s {
            write!(
                f,
                "; receive times lag the odometry stamps by {:.1} ms",
                o * 1e3
            )?;
        }
        writeln!(f)?;
        if self.trimmed_start_s > 0.0 || self.trimmed_end_s > 0.0 {
            writeln!(
                f,
                "  left out {:.2} s at the start and {:.2} s at the end, where only one topic \
                 has data",
                self.trimmed_start_s, self.trimmed_end_s
            )?;
        }
        for g in &self.gaps {
            writeln!(f, "  gap (allowed, not filled in): {g}")?;
        }
        Ok(())
    }
}

/// A recording and how it was made.
#[derive(Debug, Clone)]
pub struct Imported {
    /// The 50 Hz recording.
    pub recording: Recording,
    /// What was found along the way.
    pub report: ImportReport,
}

/// Imports a log (see the [module docs](self)). `progress` is called with the fraction read.
pub fn import(path: &Path, cfg: &ImportConfig, progress: &mut dyn FnMut(f64)) -> Result<Imported> {
    cfg.validate()
        .map_err(|e| Error::invalid(path, e.to_string()))?;
    let (file, format) = detect_format(path)?;
    let mut col = Collector::new(cfg, &file);
    let (odom_label, cmd_label) = match format {
        Format::Ros1Bag => {
            crate::bag::read_bag(&file, &mut col, progress)?;
            (cfg.odom_topic.clone(), cfg.cmd_topic.clone())
        }
        Format::Mcap => {
            crate::mcap_file::read_mcap(&file, &mut col, progress)?;
            (cfg.odom_topic.clone(), cfg.cmd_topic.clone())
        }
        Format::Csv => {
            for s in crate::csv::read_samples(&file)? {
                let ns = (s.t * 1e9).round() as i64;
                col.odom.push(OdomRaw {
                    log_ns: ns,
                    stamp_ns: Some(ns),
                    pose: s.pose,
                    vel: s.vel,
                    bad_orientation: false,
                });
                col.cmd.push(CmdRaw {
                    log_ns: ns,
                    stamp_ns: Some(ns),
                    cmd: s.cmd,
                });
            }
            col.odom_type = "columns x,y,yaw,v,omega".into();
            col.cmd_type = "columns cmd_v,cmd_omega".into();
            progress(1.0);
            ("pose columns".to_string(), "command columns".to_string())
        }
    };
    let topics = std::mem::take(&mut col.topics);
    if format != Format::Csv {
        for (label, want, n) in [
            ("odometry", &cfg.odom_topic, col.odom.len()),
            ("command", &cfg.cmd_topic, col.cmd.len()),
        ] {
            if n == 0 {
                let list = topics
                    .iter()
                    .map(|(t, i)| format!("{t} ({}, {})", i.datatype, i.count))
                    .collect::<Vec<_>>()
                    .join(", ");
                let flag = if label == "odometry" {
                    "--odom-topic"
                } else {
                    "--cmd-topic"
                };
                let what = if topics.contains_key(want.as_str()) {
                    format!("{label} topic {want} has no messages")
                } else {
                    format!("{label} topic {want} is not in the log")
                };
                return Err(Error::invalid(
                    &file,
                    format!(
                        "{what}; it has {}; choose with {flag}",
                        if list.is_empty() {
                            "no topics".to_string()
                        } else {
                            format!("topics {list}")
                        }
                    ),
                ));
            }
        }
    }
    let streams = Streams {
        path: &file,
        cfg,
        odom_label: &odom_label,
        cmd_label: &cmd_label,
    };
    let (recording, partial) = streams.build(&mut col.odom, &mut col.cmd)?;
    let report = ImportReport {
        file: file.clone(),
        format,
        topics,
        odom: (odom_label, col.odom_type.clone()),
        cmd: (cmd_label, col.cmd_type.clone()),
        frames: col.frames.clone(),
        odom_messages: col.odom.len(),
        cmd_messages: col.cmd.len(),
        time_source: cfg.time_source,
        start_ns: partial.start_ns,
        clock_offset_s: partial.clock_offset_s,
        trimmed_start_s: partial.trimmed.0,
        trimmed_end_s: partial.trimmed.1,
        gaps: partial.gaps,
        median_interval_s: partial.median_interval_s,
    };
    Ok(Imported { recording, report })
}

struct Streams<'a> {
    path: &'a Path,
    cfg: &'a ImportConfig,
    odom_label: &'a str,
    cmd_label: &'a str,
}

struct Built {
    start_ns: i64,
    clock_offset_s: Option<f64>,
    trimmed: (f64, f64),
    gaps: Vec<Gap>,
    median_interval_s: (f64, f64),
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    lflh_core::stats::median(&mut v)
}

impl Streams<'_> {
    fn err(&self, msg: String) -> Error {
        Error::invalid(self.path, msg)
    }

    /// Checks one stream's times and values; returns its gaps (relative times in s).
    fn check(
        &self,
        label: &str,
        times: &[i64],
        finite: impl Fn(usize) -> Option<&'static str>,
        t0: i64,
    ) -> Result<Vec<Gap>> {
        let rel = |ns: i64| (ns - t0) as f64 * 1e-9;
        let max_gap_ns = (self.cfg.max_gap_s * 1e9).round() as i64;
        let mut gaps = Vec::new();
        for k in 0..times.len() {
            if let Some(what) = finite(k) {
                return Err(self.err(format!(
                    "{label}: message {} at t = {:.3} s (stamp {}) has {what}",
                    k + 1,
                    rel(times[k]),
                    fmt_stamp(times[k])
                )));
            }
            if k == 0 {
                continue;
            }
            let d = times[k] - times[k - 1];
            if d <= 0 {
                return Err(self.err(format!(
                    "{label}: stamps are not increasing: message {} at t = {:.3} s (stamp {}) \
                     comes after one at t = {:.3} s",
                    k + 1,
                    rel(times[k]),
                    fmt_stamp(times[k]),
                    rel(times[k - 1])
                )));
            }
            if d > max_gap_ns {
                gaps.push(Gap {
                    topic: label.to_string(),
                    from_s: rel(times[k - 1]),
                    to_s: rel(times[k]),
                });
            }
        }
        Ok(gaps)
    }

    fn build(&self, odom: &mut [OdomRaw], cmd: &mut [CmdRaw]) -> Result<(Recording, Built)> {
        // Playback order is receive order; stable, so equal receive times keep file order.
        odom.sort_by_key(|m| m.log_ns);
        cmd.sort_by_key(|m| m.log_ns);
        let header = self.cfg.time_source == TimeSource::Header;
        let ot: Vec<i64> = odom
            .iter()
            .map(|m| (if header { m.stamp_ns } else { None }).unwrap_or(m.log_ns))
            .collect();
        let ct: Vec<i64> = cmd
            .iter()
            .map(|m| (if header { m.stamp_ns } else { None }).unwrap_or(m.log_ns))
            .collect();
        let clock_offset_s = median(
            odom.iter()
                .filter_map(|m| m.stamp_ns.map(|s| (m.log_ns - s) as f64 * 1e-9))
                .collect(),
        )
        .filter(|o| *o != 0.0);
        if header
            && cmd.iter().any(|c| c.stamp_ns.is_none())
            && let Some(o) = clock_offset_s
            && o.abs() > self.cfg.max_clock_offset_s
        {
            return Err(self.err(format!(
                "the odometry's header stamps and the log's receive times differ by {o:.3} s \
                 (median), more than {} s: the unstamped commands on {} cannot be aligned with \
                 the odometry; use --time-source log to put every topic on the receive clock",
                self.cfg.max_clock_offset_s, self.cmd_label
            )));
        }
        let t0 = ot[0];
        let mut gaps = self.check(
            self.odom_label,
            &ot,
            |k| {
                let m = &odom[k];
                if !m.pose.position().is_finite() {
                    Some("a non-finite position")
                } else if m.bad_orientation {
                    Some("an orientation that is not a unit quaternion")
                } else if !m.vel.is_finite() {
                    Some("a non-finite velocity")
                } else {
                    None
                }
            },
            t0,
        )?;
        gaps.extend(self.check(
            self.cmd_label,
            &ct,
            |k| (!cmd[k].cmd.is_finite()).then_some("a non-finite command"),
            t0,
        )?);
        gaps.sort_by(|a, b| a.from_s.total_cmp(&b.from_s));
        if !gaps.is_empty() && !self.cfg.allow_gaps {
            let mut msg = format!(
                "{} gap{} longer than {} s, which would have to be filled in: ",
                gaps.len(),
                if gaps.len() == 1 { "" } else { "s" },
                self.cfg.max_gap_s
            );
            let shown: Vec<String> = gaps.iter().take(5).map(|g| g.to_string()).collect();
            msg.push_str(&shown.join("; "));
            if gaps.len() > 5 {
                msg.push_str(&format!("; and {} more", gaps.len() - 5));
            }
            msg.push_str(&format!(
                " (t counts from the first {} message, stamp {}; raise the limit with \
                 --max-gap SECONDS, or keep the gaps as breaks in the recording with \
                 --allow-gaps)",
                self.odom_label,
                fmt_stamp(t0)
            ));
            return Err(self.err(msg));
        }
        let interval = |t: &[i64]| {
            median(t.windows(2).map(|w| (w[1] - w[0]) as f64 * 1e-9).collect()).unwrap_or(0.0)
        };
        let median_interval_s = (interval(&ot), interval(&ct));

        let start = ot[0].max(ct[0]);
        let end = *ot.last().unwrap().min(ct.last().unwrap());
        let rel = |ns: i64| (ns - t0) as f64 * 1e-9;
        if end - start < (DT * 1e9) as i64 {
            return Err(self.err(format!(
                "the two streams do not overlap in time: {} runs from t = {:.3} s to {:.3} s, \
                 {} from t = {:.3} s to {:.3} s",
                self.odom_label,
                rel(ot[0]),
                rel(*ot.last().unwrap()),
                self.cmd_label,
                rel(ct[0]),
                rel(*ct.last().unwrap())
            )));
        }
        let trimmed = (
            (start - ot[0].min(ct[0])) as f64 * 1e-9,
            (ot.last().unwrap().max(ct.last().unwrap()) - end) as f64 * 1e-9,
        );
        let max_gap_ns = (self.cfg.max_gap_s * 1e9).round() as i64;
        let mut samples = Vec::new();
        let (mut j, mut c) = (0usize, 0usize);
        let step_ns = 1e9 / RATE_HZ;
        for k in 0.. {
            // Grid times from integer counts, so the grid does not drift.
            let t = start + (k as f64 * step_ns).round() as i64;
            if t > end {
                break;
            }
            while j + 2 < ot.len() && ot[j + 1] <= t {
                j += 1;
            }
            while c + 1 < ct.len() && ct[c + 1] <= t {
                c += 1;
            }
            // Inside a gap of either stream: leave the sample out, never fill it in.
            let odom_span = ot[j + 1] - ot[j];
            let in_odom_gap = odom_span > max_gap_ns && t > ot[j] && t < ot[j + 1];
            let in_cmd_gap = c + 1 < ct.len() && ct[c + 1] - ct[c] > max_gap_ns && t > ct[c];
            if in_odom_gap || in_cmd_gap {
                continue;
            }
            let (a, b) = (&odom[j], &odom[j + 1]);
            let w = ((t - ot[j]) as f64 / odom_span as f64).clamp(0.0, 1.0);
            let lerp = |x: f64, y: f64| x + (y - x) * w;
            let yaw = wrap_angle(a.pose.yaw + wrap_angle(b.pose.yaw - a.pose.yaw) * w);
            samples.push(Sample {
                t: k as f64 / RATE_HZ,
                pose: Pose2::new(lerp(a.pose.x, b.pose.x), lerp(a.pose.y, b.pose.y), yaw),
                vel: Twist::new(lerp(a.vel.v, b.vel.v), lerp(a.vel.omega, b.vel.omega)),
                cmd: cmd[c].cmd,
            });
        }
        let recording = Recording::new(samples)
            .map_err(|e| self.err(format!("internal error: resampled recording invalid: {e}")))?;
        Ok((
            recording,
            Built {
                start_ns: start,
                clock_offset_s,
                trimmed,
                gaps,
                median_interval_s,
            },
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> ImportConfig {
        ImportConfig::default()
    }

    fn odom(log_ms: i64, x: f64, yaw: f64) -> OdomRaw {
        OdomRaw {
            log_ns: log_ms * 1_000_000,
            stamp_ns: Some(log_ms * 1_000_000),
            pose: Pose2::new(x, 2.0 * x, yaw),
            vel: Twist::new(x, -x),
            bad_orientation: false,
        }
    }

    fn cmd(log_ms: i64, v: f64) -> CmdRaw {
        CmdRaw {
            log_ns: log_ms * 1_000_000,
            stamp_ns: None,
            cmd: Twist::new(v, 0.0),
        }
    }

    fn build(c: &ImportConfig, o: &mut [OdomRaw], m: &mut [CmdRaw]) -> Result<Recording> {
        let s = Streams {
            path: Path::new("log.bag"),
            cfg: c,
            odom_label: "/odom",
            cmd_label: "/cmd_vel",
        };
        s.build(o, m).map(|r| r.0)
    }

    #[test]
    fn resampling_interpolates_odometry_and_holds_commands() {
        // Odometry every 30 ms with x = t (s), commands every 100 ms with v = index.
        let mut o: Vec<_> = (0..40)
            .map(|k| odom(30 * k, 0.03 * k as f64, 3.1 + 0.001 * k as f64))
            .collect();
        let mut m: Vec<_> = (0..12).map(|k| cmd(100 * k, k as f64)).collect();
        let r = build(&cfg(), &mut o, &mut m).unwrap();
        // Overlap 0 … 1.1 s: 56 samples.
        assert_eq!(r.len(), 56);
        for s in r.samples() {
            assert!((s.pose.x - s.t).abs() < 1e-12, "{s:?}");
            assert!((s.pose.y - 2.0 * s.t).abs() < 1e-12);
            assert!((s.vel.omega + s.t).abs() < 1e-12);
            // Compared modulo 2π, as yaw is stored wrapped.
            assert!((wrap_angle(s.pose.yaw - (3.1 + s.t / 30.0))).abs() < 1e-9);
            assert_eq!(s.cmd.v, (s.t * 10.0 + 1e-9).floor());
        }
    }

    #[test]
    fn yaw_interpolates_the_short_way_round() {
        let mut o = vec![odom(0, 0.0, 3.1), odom(20, 0.0, -3.1), odom(40, 0.0, -3.0)];
        let mut m = vec![cmd(0, 1.0), cmd(40, 1.0)];
        let r = build(&cfg(), &mut o, &mut m).unwrap();
        assert_eq!(r.len(), 3);
        // Halfway from 3.1 to −3.1 the short way is through π, not through 0.
        let mut o = vec![odom(0, 0.0, 3.1), odom(40, 0.0, -3.1)];
        let mut m = vec![cmd(0, 1.0), cmd(40, 1.0)];
        let r = build(&cfg(), &mut o, &mut m).unwrap();
        assert!((r.samples()[1].pose.yaw.abs() - std::f64::consts::PI).abs() < 1e-9);
    }

    #[test]
    fn gaps_are_refused_or_kept_as_breaks() {
        let mk = || {
            let mut o: Vec<_> = (0..100)
                .map(|k| odom(20 * k, 0.02 * k as f64, 0.0))
                .collect();
            o.retain(|x| !(500_000_000..1_000_000_000).contains(&x.log_ns));
            let m: Vec<_> = (0..40).map(|k| cmd(50 * k, 0.5)).collect();
            (o, m)
        };
        let (mut o, mut m) = mk();
        let e = build(&cfg(), &mut o, &mut m).unwrap_err().to_string();
        assert_eq!(
            e,
            "log.bag: 1 gap longer than 0.2 s, which would have to be filled in: /odom: no \
             message for 0.520 s, from t = 0.480 s to t = 1.000 s (t counts from the first \
             /odom message, stamp 0.000000000 s; raise the limit with --max-gap SECONDS, or \
             keep the gaps as breaks in the recording with --allow-gaps)"
        );
        let (mut o, mut m) = mk();
        let c = ImportConfig {
            allow_gaps: true,
            ..cfg()
        };
        let r = build(&c, &mut o, &mut m).unwrap();
        let segs = r.segments();
        assert_eq!(segs.len(), 2);
        // Samples up to 0.48 s, then from 1.0 s on: nothing in between was made up.
        let s = r.samples();
        assert!((s[segs[0].end - 1].t - 0.48).abs() < 1e-9);
        assert!((s[segs[1].start].t - 1.0).abs() < 1e-9);
        // A larger limit bridges it.
        let (mut o, mut m) = mk();
        let c = ImportConfig {
            max_gap_s: 0.6,
            ..cfg()
        };
        assert_eq!(build(&c, &mut o, &mut m).unwrap().segments().len(), 1);
    }

    #[test]
    fn command_gaps_count_too() {
        let mut o: Vec<_> = (0..100).map(|k| odom(20 * k, 0.0, 0.0)).collect();
        let mut m = vec![cmd(0, 0.5), cmd(100, 0.5), cmd(1500, 0.5), cmd(1980, 0.5)];
        let e = build(&cfg(), &mut o, &mut m).unwrap_err().to_string();
        assert!(
            e.contains("/cmd_vel: no message for 1.400 s, from t = 0.100 s"),
            "{e}"
        );
        assert!(e.contains("/cmd_vel: no message for 0.480 s"), "{e}");
        assert!(e.starts_with("log.bag: 2 gaps"), "{e}");
    }

    #[test]
    fn bad_values_and_stamps_name_topic_and_time() {
        let mut o: Vec<_> = (0..50).map(|k| odom(20 * k, 0.0, 0.0)).collect();
        o[10].pose.x = f64::NAN;
        let mut m = vec![cmd(0, 0.5), cmd(100, 0.5)];
        let e = build(&cfg(), &mut o, &mut m).unwrap_err().to_string();
        assert_eq!(
            e,
            "log.bag: /odom: message 11 at t = 0.200 s (stamp 0.200000000 s) has a \
             non-finite position"
        );
        let mut o: Vec<_> = (0..50).map(|k| odom(20 * k, 0.0, 0.0)).collect();
        o[20].stamp_ns = Some(300_000_000);
        let e = build(&cfg(), &mut o, &mut m).unwrap_err().to_string();
        assert!(
            e.contains("/odom: stamps are not increasing: message 21 at t = 0.300 s"),
            "{e}"
        );
        // On the receive clock the same stream is fine.
        let c = ImportConfig {
            time_source: TimeSource::Log,
            ..cfg()
        };
        let mut m: Vec<_> = (0..20).map(|k| cmd(50 * k, 0.5)).collect();
        assert!(build(&c, &mut o, &mut m).is_ok());
    }

    #[test]
    fn clocks_that_disagree_are_refused() {
        let mut o: Vec<_> = (0..50).map(|k| odom(20 * k, 0.0, 0.0)).collect();
        for x in &mut o {
            x.stamp_ns = Some(x.log_ns - 3_000_000_000);
        }
        let mut m: Vec<_> = (0..20).map(|k| cmd(50 * k, 0.5)).collect();
        let e = build(&cfg(), &mut o, &mut m).unwrap_err().to_string();
        assert!(e.contains("differ by 3.000 s"), "{e}");
        assert!(e.contains("--time-source log"), "{e}");
        let c = ImportConfig {
            time_source: TimeSource::Log,
            ..cfg()
        };
        assert_eq!(build(&c, &mut o, &mut m).unwrap().len(), 48);
    }

    #[test]
    fn formats_are_told_by_content() {
        let d = tempfile::tempdir().unwrap();
        let w = |name: &str, bytes: &[u8]| {
            let p = d.path().join(name);
            std::fs::write(&p, bytes).unwrap();
            p
        };
        let p = w("a.log", b"#ROSBAG V2.0\nxxxx");
        assert_eq!(detect_format(&p).unwrap().1, Format::Ros1Bag);
        let p = w("b.bin", b"\x89MCAP0\r\nxxxx");
        assert_eq!(detect_format(&p).unwrap().1, Format::Mcap);
        let p = w("c.txt", b"t,x,y,yaw,v,omega,cmd_v,cmd_omega\n");
        assert_eq!(detect_format(&p).unwrap().1, Format::Csv);
        let p = w("d.bag", b"hello");
        let e = detect_format(&p).unwrap_err().to_string();
        assert!(e.ends_with("named .bag but does not start with `#ROSBAG V2.0` (damaged?)"));
        let p = w("e.bag", b"#ROSBAG V1.2\n");
        assert!(detect_format(&p).unwrap_err().to_string().contains("V1.2"));
        let p = w("f.db3", b"SQLite format 3\0");
        assert!(
            detect_format(&p)
                .unwrap_err()
                .to_string()
                .contains("ros2 bag convert")
        );
        let p = w("g.xyz", b"");
        assert!(detect_format(&p).unwrap_err().to_string().contains("empty"));
        // A ROS 2 bag directory resolves to its MCAP file.
        let bagdir = d.path().join("rosbag2");
        std::fs::create_dir(&bagdir).unwrap();
        std::fs::write(bagdir.join("metadata.yaml"), "x").unwrap();
        std::fs::write(bagdir.join("rosbag2_0.mcap"), b"\x89MCAP0\r\n").unwrap();
        let (f, fmt) = detect_format(&bagdir).unwrap();
        assert_eq!(fmt, Format::Mcap);
        assert!(f.ends_with("rosbag2_0.mcap"));
    }
}
