//! The ROS 2 message types of dyna-lflh (as in ROS 2 Jazzy; Humble's are the same for these),
//! written by hand from the interface definitions, for the ROS 2 node, the simulator over
//! ROS 2 and the ROS 2 episode logs.
//!
//! ROS 2 differs from ROS 1 where it matters here: `std_msgs/Header` has no `seq` and its
//! stamp is `builtin_interfaces/Time` (signed seconds, unsigned nanoseconds), durations are
//! `builtin_interfaces/Duration`, and `visualization_msgs/Marker` has gained a texture, UV
//! coordinates and an embedded mesh. Every other nested type (points, poses, twists,
//! covariances, colours, transforms) has the same fields in the same order, so those are the
//! ROS 1 structs of the crate root, reused. The wire format is CDR (little-endian, with the
//! 4-byte encapsulation header): [`to_cdr`] and [`from_cdr`], through the same serde field
//! order, write and read what `rclpy` and `rclcpp` do.
//!
//! Conversions to and from the ROS 1 types ([`From`]) let the node's logic, written once
//! against the ROS 1 types, serve both ROS versions.

use crate::{ColorRGBA, Point, Pose, Transform, Twist, TwistWithCovariance, Vector3};
use crate::{MsgError, PoseWithCovariance};
use serde::{Deserialize, Serialize};

/// A ROS 2 message type's identity: its package, its name and its definition, what DDS type
/// names and MCAP `ros2msg` schemas are made of.
pub trait Ros2Msg {
    /// Package (`sensor_msgs`).
    const PACKAGE: &'static str;
    /// Type name within the package's `msg` namespace (`LaserScan`).
    const NAME: &'static str;
    /// Full definition: its own fields, then each dependency after a separator line and
    /// `MSG: package/Type`, as rosbag2 stores it in an MCAP schema.
    const DEFINITION: &'static str;
}

/// The full type name, `package/msg/Name`, as rosbag2 and MCAP schemas write it.
pub fn type_name<T: Ros2Msg>() -> String {
    format!("{}/msg/{}", T::PACKAGE, T::NAME)
}

/// `builtin_interfaces/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds (signed).
    pub sec: i32,
    /// Nanoseconds, 0 … 999 999 999.
    pub nanosec: u32,
}

impl Time {
    /// The time `ns` nanoseconds after the epoch (seconds beyond `i32::MAX` saturate).
    pub fn from_nanos(ns: u64) -> Time {
        Time {
            sec: (ns / 1_000_000_000).min(i32::MAX as u64) as i32,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    /// Nanoseconds since the epoch; `None` before it (ROS 2 allows negative seconds).
    pub fn to_nanos(self) -> Option<u64> {
        (self.sec >= 0 && self.nanosec < 1_000_000_000)
            .then(|| self.sec as u64 * 1_000_000_000 + self.nanosec as u64)
    }

    /// Seconds since the epoch, as a float.
    pub fn to_sec(self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

impl From<crate::Time> for Time {
    fn from(t: crate::Time) -> Time {
        Time::from_nanos(t.to_nanos())
    }
}

/// `builtin_interfaces/Duration`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Duration {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds, 0 … 999 999 999.
    pub nanosec: u32,
}

/// `std_msgs/Header` (ROS 2: no sequence number).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Header {
    /// Stamp.
    pub stamp: Time,
    /// Frame.
    pub frame_id: String,
}

impl From<crate::Header> for Header {
    fn from(h: crate::Header) -> Header {
        Header {
            stamp: h.stamp.into(),
            frame_id: h.frame_id,
        }
    }
}

impl Header {
    /// The ROS 1 header of the same stamp and frame, or why there is none: a stamp before the
    /// epoch, which ROS 1 time cannot hold.
    pub fn to_ros1(&self) -> Result<crate::Header, MsgError> {
        let ns = self.stamp.to_nanos().ok_or_else(|| {
            MsgError(format!(
                "header stamp {}.{:09} s is before the epoch",
                self.stamp.sec, self.stamp.nanosec
            ))
        })?;
        Ok(crate::Header {
            seq: 0,
            stamp: crate::Time::from_nanos(ns),
            frame_id: self.frame_id.clone(),
        })
    }
}

/// `geometry_msgs/PoseStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Header.
    pub header: Header,
    /// Pose.
    pub pose: Pose,
}

/// `geometry_msgs/TwistStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TwistStamped {
    /// Header.
    pub header: Header,
    /// Twist.
    pub twist: Twist,
}

/// `nav_msgs/Odometry`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Odometry {
    /// Header (the pose's frame).
    pub header: Header,
    /// The twist's frame.
    pub child_frame_id: String,
    /// Pose.
    pub pose: PoseWithCovariance,
    /// Twist.
    pub twist: TwistWithCovariance,
}

/// `nav_msgs/Path`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Path {
    /// Header.
    pub header: Header,
    /// Poses.
    pub poses: Vec<PoseStamped>,
}

/// `sensor_msgs/LaserScan`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LaserScan {
    /// Header.
    pub header: Header,
    /// First beam's angle (rad).
    pub angle_min: f32,
    /// Last beam's angle (rad).
    pub angle_max: f32,
    /// Angle between beams (rad).
    pub angle_increment: f32,
    /// Time between beams (s).
    pub time_increment: f32,
    /// Time between scans (s).
    pub scan_time: f32,
    /// Minimum range (m).
    pub range_min: f32,
    /// Maximum range (m).
    pub range_max: f32,
    /// Ranges (m).
    pub ranges: Vec<f32>,
    /// Intensities.
    pub intensities: Vec<f32>,
}

/// `geometry_msgs/TransformStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Header (the parent frame).
    pub header: Header,
    /// Child frame.
    pub child_frame_id: String,
    /// Transform.
    pub transform: Transform,
}

/// `tf2_msgs/TFMessage`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TFMessage {
    /// Transforms.
    pub transforms: Vec<TransformStamped>,
}

/// `rosgraph_msgs/Clock`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Clock {
    /// Simulated time.
    pub clock: Time,
}

/// `sensor_msgs/CompressedImage` (a marker's texture).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct CompressedImage {
    /// Header.
    pub header: Header,
    /// Format.
    pub format: String,
    /// Bytes.
    pub data: Vec<u8>,
}

/// `visualization_msgs/UVCoordinate`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct UVCoordinate {
    /// u.
    pub u: f32,
    /// v.
    pub v: f32,
}

/// `visualization_msgs/MeshFile`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct MeshFile {
    /// File name.
    pub filename: String,
    /// Bytes.
    pub data: Vec<u8>,
}

/// `visualization_msgs/Marker` (ROS 2's, with texture and mesh fields).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Marker {
    /// Header.
    pub header: Header,
    /// Namespace.
    pub ns: String,
    /// Id within the namespace.
    pub id: i32,
    /// Shape (`type` on the wire).
    #[serde(rename = "type")]
    pub kind: i32,
    /// Add, modify, delete.
    pub action: i32,
    /// Pose.
    pub pose: Pose,
    /// Scale.
    pub scale: Vector3,
    /// Colour.
    pub color: ColorRGBA,
    /// Lifetime (zero: forever).
    pub lifetime: Duration,
    /// Whether the marker follows its frame.
    pub frame_locked: bool,
    /// Points of line and list shapes.
    pub points: Vec<Point>,
    /// Per-point colours.
    pub colors: Vec<ColorRGBA>,
    /// Texture resource.
    pub texture_resource: String,
    /// Texture.
    pub texture: CompressedImage,
    /// Texture coordinates.
    pub uv_coordinates: Vec<UVCoordinate>,
    /// Text.
    pub text: String,
    /// Mesh resource.
    pub mesh_resource: String,
    /// Embedded mesh.
    pub mesh_file: MeshFile,
    /// Whether a mesh uses its own materials.
    pub mesh_use_embedded_materials: bool,
}

impl Marker {
    /// Shape: a line through the points.
    pub const LINE_STRIP: i32 = 4;
    /// Shape: text facing the viewer.
    pub const TEXT_VIEW_FACING: i32 = 9;
    /// Shape: a sphere.
    pub const SPHERE: i32 = 2;
}

/// `visualization_msgs/MarkerArray`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MarkerArray {
    /// Markers.
    pub markers: Vec<Marker>,
}

// ROS 1 → ROS 2: the same content (a ROS 1 sequence number is dropped).

impl From<crate::PoseStamped> for PoseStamped {
    fn from(m: crate::PoseStamped) -> Self {
        PoseStamped {
            header: m.header.into(),
            pose: m.pose,
        }
    }
}

impl From<crate::TwistStamped> for TwistStamped {
    fn from(m: crate::TwistStamped) -> Self {
        TwistStamped {
            header: m.header.into(),
            twist: m.twist,
        }
    }
}

impl From<crate::Odometry> for Odometry {
    fn from(m: crate::Odometry) -> Self {
        Odometry {
            header: m.header.into(),
            child_frame_id: m.child_frame_id,
            pose: m.pose,
            twist: m.twist,
        }
    }
}

impl From<crate::Path> for Path {
    fn from(m: crate::Path) -> Self {
        Path {
            header: m.header.into(),
            poses: m.poses.into_iter().map(Into::into).collect(),
        }
    }
}

impl From<crate::LaserScan> for LaserScan {
    fn from(m: crate::LaserScan) -> Self {
        LaserScan {
            header: m.header.into(),
            angle_min: m.angle_min,
            angle_max: m.angle_max,
            angle_increment: m.angle_increment,
            time_increment: m.time_increment,
            scan_time: m.scan_time,
            range_min: m.range_min,
            range_max: m.range_max,
            ranges: m.ranges,
            intensities: m.intensities,
        }
    }
}

impl From<crate::TransformStamped> for TransformStamped {
    fn from(m: crate::TransformStamped) -> Self {
        TransformStamped {
            header: m.header.into(),
            child_frame_id: m.child_frame_id,
            transform: m.transform,
        }
    }
}

impl From<crate::TFMessage> for TFMessage {
    fn from(m: crate::TFMessage) -> Self {
        TFMessage {
            transforms: m.transforms.into_iter().map(Into::into).collect(),
        }
    }
}

impl From<crate::Marker> for Marker {
    fn from(m: crate::Marker) -> Self {
        Marker {
            header: m.header.into(),
            ns: m.ns,
            id: m.id,
            kind: m.kind,
            action: m.action,
            pose: m.pose,
            scale: m.scale,
            color: m.color,
            lifetime: Duration {
                sec: m.lifetime.secs,
                nanosec: m.lifetime.nsecs.max(0) as u32,
            },
            frame_locked: m.frame_locked,
            points: m.points,
            colors: m.colors,
            text: m.text,
            mesh_resource: m.mesh_resource,
            mesh_use_embedded_materials: m.mesh_use_embedded_materials,
            ..Default::default()
        }
    }
}

impl From<crate::MarkerArray> for MarkerArray {
    fn from(m: crate::MarkerArray) -> Self {
        MarkerArray {
            markers: m.markers.into_iter().map(Into::into).collect(),
        }
    }
}

// ROS 2 → ROS 1, for the node's shared logic: fails only on a stamp before the epoch.

impl LaserScan {
    /// The same scan as a ROS 1 message.
    pub fn to_ros1(&self) -> Result<crate::LaserScan, MsgError> {
        Ok(crate::LaserScan {
            header: self.header.to_ros1()?,
            angle_min: self.angle_min,
            angle_max: self.angle_max,
            angle_increment: self.angle_increment,
            time_increment: self.time_increment,
            scan_time: self.scan_time,
            range_min: self.range_min,
            range_max: self.range_max,
            ranges: self.ranges.clone(),
            intensities: Vec::new(),
        })
    }
}

impl Odometry {
    /// The same odometry as a ROS 1 message.
    pub fn to_ros1(&self) -> Result<crate::Odometry, MsgError> {
        Ok(crate::Odometry {
            header: self.header.to_ros1()?,
            child_frame_id: self.child_frame_id.clone(),
            pose: self.pose,
            twist: self.twist,
        })
    }
}

impl Path {
    /// The same path as a ROS 1 message (the poses' own stamps are not needed and dropped).
    pub fn to_ros1(&self) -> Result<crate::Path, MsgError> {
        let header = self.header.to_ros1()?;
        Ok(crate::Path {
            poses: self
                .poses
                .iter()
                .map(|p| crate::PoseStamped {
                    header: crate::Header {
                        frame_id: p.header.frame_id.clone(),
                        ..header.clone()
                    },
                    pose: p.pose,
                })
                .collect(),
            header,
        })
    }
}

// Definitions: comments dropped; order, types and constants as in the interface files.

macro_rules! full_def2 {
    ($own:expr $(, $name:literal => $def:expr)* $(,)?) => {
        concat!($own $(, "\n================================================================================\nMSG: ", $name, "\n", $def)*)
    };
}
macro_rules! time2 {
    () => {
        "int32 sec\nuint32 nanosec\n"
    };
}
macro_rules! header2 {
    () => {
        "builtin_interfaces/Time stamp\nstring frame_id\n"
    };
}
macro_rules! xyz {
    () => {
        "float64 x\nfloat64 y\nfloat64 z\n"
    };
}
macro_rules! quat {
    () => {
        "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
    };
}
macro_rules! pose2 {
    () => {
        "Point position\nQuaternion orientation\n"
    };
}
macro_rules! twist2 {
    () => {
        "Vector3  linear\nVector3  angular\n"
    };
}

macro_rules! ros2_msg {
    ($t:ty, $pkg:literal, $name:literal, $def:expr) => {
        impl Ros2Msg for $t {
            const PACKAGE: &'static str = $pkg;
            const NAME: &'static str = $name;
            const DEFINITION: &'static str = $def;
        }
    };
}

ros2_msg!(
    Clock,
    "rosgraph_msgs",
    "Clock",
    full_def2!("builtin_interfaces/Time clock\n", "builtin_interfaces/Time" => time2!())
);
ros2_msg!(
    crate::Twist,
    "geometry_msgs",
    "Twist",
    full_def2!(twist2!(), "geometry_msgs/Vector3" => xyz!())
);
ros2_msg!(
    TwistStamped,
    "geometry_msgs",
    "TwistStamped",
    full_def2!(
        "std_msgs/Header header\nTwist twist\n",
        "std_msgs/Header" => header2!(),
        "builtin_interfaces/Time" => time2!(),
        "geometry_msgs/Twist" => twist2!(),
        "geometry_msgs/Vector3" => xyz!(),
    )
);
ros2_msg!(
    PoseStamped,
    "geometry_msgs",
    "PoseStamped",
    full_def2!(
        "std_msgs/Header header\nPose pose\n",
        "std_msgs/Header" => header2!(),
        "builtin_interfaces/Time" => time2!(),
        "geometry_msgs/Pose" => pose2!(),
        "geometry_msgs/Point" => xyz!(),
        "geometry_msgs/Quaternion" => quat!(),
    )
);
ros2_msg!(
    Odometry,
    "nav_msgs",
    "Odometry",
    full_def2!(
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
        "std_msgs/Header" => header2!(),
        "builtin_interfaces/Time" => time2!(),
        "geometry_msgs/PoseWithCovariance" => "Pose pose\nfloat64[36] covariance\n",
        "geometry_msgs/Pose" => pose2!(),
        "geometry_msgs/Point" => xyz!(),
        "geometry_msgs/Quaternion" => quat!(),
        "geometry_msgs/TwistWithCovariance" => "Twist twist\nfloat64[36] covariance\n",
        "geometry_msgs/Twist" => twist2!(),
        "geometry_msgs/Vector3" => xyz!(),
    )
);
ros2_msg!(
    Path,
    "nav_msgs",
    "Path",
    full_def2!(
        "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n",
        "std_msgs/Header" => header2!(),
        "builtin_interfaces/Time" => time2!(),
        "geometry_msgs/PoseStamped" => "std_msgs/Header header\nPose pose\n",
        "geometry_msgs/Pose" => pose2!(),
        "geometry_msgs/Point" => xyz!(),
        "geometry_msgs/Quaternion" => quat!(),
    )
);
ros2_msg!(
    LaserScan,
    "sensor_msgs",
    "LaserScan",
    full_def2!(
        "std_msgs/Header header\nfloat32 angle_min\nfloat32 angle_max\nfloat32 angle_increment\nfloat32 time_increment\nfloat32 scan_time\nfloat32 range_min\nfloat32 range_max\nfloat32[] ranges\nfloat32[] intensities\n",
        "std_msgs/Header" => header2!(),
        "builtin_interfaces/Time" => time2!(),
    )
);
ros2_msg!(
    TFMessage,
    "tf2_msgs",
    "TFMessage",
    full_def2!(
        "geometry_msgs/TransformStamped[] transforms\n",
        "geometry_msgs/TransformStamped" => "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
        "std_msgs/Header" => header2!(),
        "builtin_interfaces/Time" => time2!(),
        "geometry_msgs/Transform" => "Vector3 translation\nQuaternion rotation\n",
        "geometry_msgs/Vector3" => xyz!(),
        "geometry_msgs/Quaternion" => quat!(),
    )
);
ros2_msg!(
    MarkerArray,
    "visualization_msgs",
    "MarkerArray",
    full_def2!(
        "Marker[] markers\n",
        "visualization_msgs/Marker" => "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\nint32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\nint32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\nint32 ARROW_STRIP=12\nint32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\nstd_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\ngeometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\nbuiltin_interfaces/Duration lifetime\nbool frame_locked\ngeometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\nstring texture_resource\nsensor_msgs/CompressedImage texture\nUVCoordinate[] uv_coordinates\nstring text\nstring mesh_resource\nMeshFile mesh_file\nbool mesh_use_embedded_materials\n",
        "std_msgs/Header" => header2!(),
        "builtin_interfaces/Time" => time2!(),
        "geometry_msgs/Pose" => pose2!(),
        "geometry_msgs/Point" => xyz!(),
        "geometry_msgs/Quaternion" => quat!(),
        "geometry_msgs/Vector3" => xyz!(),
        "std_msgs/ColorRGBA" => "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n",
        "builtin_interfaces/Duration" => time2!(),
        "sensor_msgs/CompressedImage" => "std_msgs/Header header\nstring format\nuint8[] data\n",
        "visualization_msgs/UVCoordinate" => "float32 u\nfloat32 v\n",
        "visualization_msgs/MeshFile" => "string filename\nuint8[] data\n",
    )
);

/// CDR encapsulation header of little-endian plain CDR (what ROS 2 writes).
const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// ROS 2 serialisation of a message: the encapsulation header, then little-endian CDR (what
/// a DDS sample and an MCAP `cdr` message hold).
pub fn to_cdr<T: Serialize>(msg: &T) -> Vec<u8> {
    let mut out = CDR_LE.to_vec();
    out.extend(
        cdr_encoding::to_vec::<T, byteorder::LittleEndian>(msg)
            .expect("CDR serialisation cannot fail for these types"),
    );
    out
}

/// Parses ROS 2 bytes (with their encapsulation header; either byte order) as a `T`.
pub fn from_cdr<T: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<T, MsgError> {
    if bytes.len() < 4 {
        return Err(MsgError(format!(
            "{} bytes cannot hold a CDR encapsulation header",
            bytes.len()
        )));
    }
    let body = &bytes[4..];
    let r = match bytes[1] {
        0x01 => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body),
        0x00 => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
        k => {
            return Err(MsgError(format!(
                "CDR encapsulation kind {k:#04x} is not plain CDR"
            )));
        }
    };
    r.map(|(v, _)| v).map_err(|e| MsgError(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdr_round_trips_and_aligns_like_ros() {
        let m = Odometry {
            header: Header {
                stamp: Time {
                    sec: 3,
                    nanosec: 250,
                },
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            ..Default::default()
        };
        let b = to_cdr(&m);
        // Header: sec(4) nanosec(4) len(4) "odom\0"(5), then child_frame_id's length at the
        // next multiple of 4 (offset 20 of the body).
        assert_eq!(&b[..4], &CDR_LE);
        assert_eq!(&b[4..8], &3i32.to_le_bytes());
        assert_eq!(&b[12..16], &5u32.to_le_bytes());
        assert_eq!(&b[16..21], b"odom\0");
        assert_eq!(&b[24..28], &10u32.to_le_bytes());
        let back: Odometry = from_cdr(&b).unwrap();
        assert_eq!(back, m);
        let q = crate::Quaternion::from_yaw(0.3);
        assert!((q.yaw() - 0.3).abs() < 1e-12);
    }

    #[test]
    fn header_before_the_epoch_has_no_ros1_form() {
        let h = Header {
            stamp: Time {
                sec: -1,
                nanosec: 0,
            },
            frame_id: String::new(),
        };
        assert!(h.to_ros1().is_err());
        let t = Time::from_nanos(1_500_000_000);
        assert_eq!(t.to_nanos(), Some(1_500_000_000));
        assert_eq!(Header::from(h.to_ros1().unwrap_or_default()).stamp.sec, 0);
    }
}
