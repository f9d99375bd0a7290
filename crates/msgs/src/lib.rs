//! The ROS 1 message types of dyna-lflh, written by hand from the message specifications
//! (`std_msgs`, `geometry_msgs`, `sensor_msgs`, `nav_msgs`, `tf2_msgs`, `rosgraph_msgs`,
//! `visualization_msgs` as in ROS Noetic): one set for the log import (`lflh-io`, which
//! decodes odometry and commands from bags and MCAP files into them) and the ROS 1 edges
//! (`lflh-ros`: the node, the simulator bridge and the episode logs).
//!
//! Each type is a plain struct whose serde field order is its wire order, so ROS 1
//! serialisation (`roslibrust_serde_rosmsg`, [`to_bytes`]) writes exactly what `roscpp` and
//! `rospy` read. Each carries ([`RosMsg`]) its type name, its MD5 sum (what a ROS 1
//! connection header checks) and its full definition text with dependencies (what `rosbag`,
//! MCAP readers and Foxglove decode with); with the `roslibrust` feature it also implements
//! roslibrust's message trait. `lflh-ros`'s tests check the sums, the definitions and the
//! bytes against ROS's own Python message classes; `lflh-io`'s check its decoders against
//! [`to_bytes`].
#![warn(missing_docs)]

pub mod ros2;

use serde::{Deserialize, Serialize};

/// A ROS 1 message type's identity: what a connection header, a bag and an MCAP schema
/// name it by.
pub trait RosMsg {
    /// Type name (`package/Type`).
    const NAME: &'static str;
    /// MD5 sum of the definition, as `genmsg` computes it.
    const MD5: &'static str;
    /// Full definition: its own text, then each dependency after a separator line.
    const DEFINITION: &'static str;
}

/// Bytes that are not a message of the type asked for.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct MsgError(pub String);

/// A ROS `time`: seconds and nanoseconds since the epoch of the clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub secs: u32,
    /// Nanoseconds, 0 … 999 999 999.
    pub nsecs: u32,
}

impl Time {
    /// The time `t` seconds after the epoch (rounded to the nanosecond; negative is clamped
    /// to zero, as ROS 1 time cannot be negative).
    pub fn from_sec(t: f64) -> Time {
        let ns = (t.max(0.0) * 1e9).round() as u64;
        Time {
            secs: (ns / 1_000_000_000) as u32,
            nsecs: (ns % 1_000_000_000) as u32,
        }
    }

    /// The time `ns` nanoseconds after the epoch.
    pub fn from_nanos(ns: u64) -> Time {
        Time {
            secs: (ns / 1_000_000_000) as u32,
            nsecs: (ns % 1_000_000_000) as u32,
        }
    }

    /// Seconds since the epoch.
    pub fn to_sec(self) -> f64 {
        self.secs as f64 + self.nsecs as f64 / 1e9
    }

    /// Nanoseconds since the epoch.
    pub fn to_nanos(self) -> u64 {
        self.secs as u64 * 1_000_000_000 + self.nsecs as u64
    }
}

/// A ROS `duration`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Duration {
    /// Whole seconds.
    pub secs: i32,
    /// Nanoseconds.
    pub nsecs: i32,
}

/// `std_msgs/Header`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Header {
    /// Sequence number (filled in by publishers that care).
    pub seq: u32,
    /// Time of the data.
    pub stamp: Time,
    /// Frame of the data.
    pub frame_id: String,
}

/// `geometry_msgs/Point`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Point {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// z (m).
    pub z: f64,
}

/// `geometry_msgs/Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion::from_yaw(0.0)
    }
}

impl Quaternion {
    /// A rotation by `yaw` about z.
    pub fn from_yaw(yaw: f64) -> Quaternion {
        let (s, c) = (0.5 * yaw).sin_cos();
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }

    /// The yaw of this rotation (its heading projected onto the ground plane).
    pub fn yaw(&self) -> f64 {
        let (x, y, z, w) = (self.x, self.y, self.z, self.w);
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }

    /// The yaw, or `None` when the quaternion is far from unit length (a zero quaternion is
    /// what an unset orientation looks like in a log).
    pub fn unit_yaw(&self) -> Option<f64> {
        let (x, y, z, w) = (self.x, self.y, self.z, self.w);
        let n2 = x * x + y * y + z * z + w * w;
        if !(n2.is_finite() && (n2 - 1.0).abs() < 1e-3) {
            return None;
        }
        Some(self.yaw())
    }
}

/// `geometry_msgs/Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// Position.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/PoseStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Header.
    pub header: Header,
    /// Pose.
    pub pose: Pose,
}

/// `geometry_msgs/Twist`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Twist {
    /// Linear velocity (m/s).
    pub linear: Vector3,
    /// Angular velocity (rad/s).
    pub angular: Vector3,
}

/// `geometry_msgs/TwistStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TwistStamped {
    /// Header.
    pub header: Header,
    /// Twist.
    pub twist: Twist,
}

/// A row-major 6 × 6 covariance (`float64[36]`: fixed length, so no length prefix).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Covariance(pub [f64; 36]);

impl Default for Covariance {
    fn default() -> Self {
        Covariance([0.0; 36])
    }
}

impl Serialize for Covariance {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple;
        let mut t = s.serialize_tuple(36)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for Covariance {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Covariance;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("36 float64 values")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut a: A,
            ) -> Result<Covariance, A::Error> {
                let mut out = [0.0; 36];
                for (k, v) in out.iter_mut().enumerate() {
                    *v = a
                        .next_element()?
                        .ok_or_else(|| serde::de::Error::invalid_length(k, &self))?;
                }
                Ok(Covariance(out))
            }
        }
        d.deserialize_tuple(36, V)
    }
}

/// `geometry_msgs/PoseWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// Pose.
    pub pose: Pose,
    /// Covariance of (x, y, z, roll, pitch, yaw).
    pub covariance: Covariance,
}

/// `geometry_msgs/TwistWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// Twist.
    pub twist: Twist,
    /// Covariance.
    pub covariance: Covariance,
}

/// `nav_msgs/Odometry`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Odometry {
    /// Header (the pose's frame, usually `odom`).
    pub header: Header,
    /// Frame of the twist (the robot's base).
    pub child_frame_id: String,
    /// Pose in the header's frame.
    pub pose: PoseWithCovariance,
    /// Velocity in the child frame.
    pub twist: TwistWithCovariance,
}

/// `nav_msgs/Path`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Path {
    /// Header.
    pub header: Header,
    /// Poses, start to goal.
    pub poses: Vec<PoseStamped>,
}

/// `sensor_msgs/LaserScan`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LaserScan {
    /// Header (stamp of the first beam, the laser's frame).
    pub header: Header,
    /// Angle of the first beam (rad).
    pub angle_min: f32,
    /// Angle of the last beam (rad).
    pub angle_max: f32,
    /// Angle between beams (rad).
    pub angle_increment: f32,
    /// Time between beams (s).
    pub time_increment: f32,
    /// Time between scans (s).
    pub scan_time: f32,
    /// Minimum valid range (m).
    pub range_min: f32,
    /// Maximum valid range (m).
    pub range_max: f32,
    /// Ranges (m); see REP 117 for ±inf and NaN.
    pub ranges: Vec<f32>,
    /// Intensities (device units; may be empty).
    pub intensities: Vec<f32>,
}

/// `geometry_msgs/Transform`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Transform {
    /// Translation.
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

/// `geometry_msgs/TransformStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Header (the parent frame).
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// Child pose in the parent frame.
    pub transform: Transform,
}

/// `tf2_msgs/TFMessage` (what `/tf` and `/tf_static` carry).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TFMessage {
    /// Transforms.
    pub transforms: Vec<TransformStamped>,
}

/// `rosgraph_msgs/Clock` (what `/clock` carries under simulated time).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Clock {
    /// Current simulated time.
    pub clock: Time,
}

/// `std_msgs/ColorRGBA`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ColorRGBA {
    /// Red, 0 … 1.
    pub r: f32,
    /// Green.
    pub g: f32,
    /// Blue.
    pub b: f32,
    /// Opacity.
    pub a: f32,
}

/// `visualization_msgs/Marker`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Marker {
    /// Header.
    pub header: Header,
    /// Namespace.
    pub ns: String,
    /// Id within the namespace.
    pub id: i32,
    /// Shape ([`Marker::CUBE`], [`Marker::CYLINDER`], [`Marker::LINE_LIST`], …).
    #[serde(rename = "type")]
    pub kind: i32,
    /// [`Marker::ADD`] or a deletion.
    pub action: i32,
    /// Pose.
    pub pose: Pose,
    /// Size (m).
    pub scale: Vector3,
    /// Colour.
    pub color: ColorRGBA,
    /// How long it stays (zero: until replaced).
    pub lifetime: Duration,
    /// Whether it moves with its frame.
    pub frame_locked: bool,
    /// Points of line and point markers.
    pub points: Vec<Point>,
    /// Per-point colours.
    pub colors: Vec<ColorRGBA>,
    /// Text of text markers.
    pub text: String,
    /// Mesh of mesh markers.
    pub mesh_resource: String,
    /// Whether a mesh uses its own materials.
    pub mesh_use_embedded_materials: bool,
}

impl Marker {
    /// `type` of a box.
    pub const CUBE: i32 = 1;
    /// `type` of a cylinder (an ellipse when x and y scale differ).
    pub const CYLINDER: i32 = 3;
    /// `type` of a set of line segments (pairs of points).
    pub const LINE_LIST: i32 = 5;
    /// `action` that adds or replaces.
    pub const ADD: i32 = 0;
    /// `action` that deletes every marker.
    pub const DELETEALL: i32 = 3;
}

/// `visualization_msgs/MarkerArray`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MarkerArray {
    /// Markers.
    pub markers: Vec<Marker>,
}

// Definitions: comments dropped; order, types and constants as in the specifications.

/// The full definition of a message: its own text, then each dependency after a separator
/// line and `MSG: type`, as `gendeps --cat` writes it.
macro_rules! full_def {
    ($own:expr $(, $name:literal => $def:expr)* $(,)?) => {
        concat!($own $(, "\n================================================================================\nMSG: ", $name, "\n", $def)*)
    };
}

macro_rules! ros_msg {
    ($t:ty, $name:literal, $md5:literal, $def:expr) => {
        impl RosMsg for $t {
            const NAME: &'static str = $name;
            const MD5: &'static str = $md5;
            const DEFINITION: &'static str = $def;
        }
        #[cfg(feature = "roslibrust")]
        impl roslibrust::RosMessageType for $t {
            const DESCRIPTION: roslibrust::MessageDescriptor =
                roslibrust::MessageDescriptor::new::<Self>($name, $md5, $def, "", &[0; 32]);
        }
    };
}

// `concat!` takes only literals, so the shared pieces are repeated as literals through
// these macros.
macro_rules! header {
    () => {
        "uint32 seq\ntime stamp\nstring frame_id\n"
    };
}
macro_rules! point {
    () => {
        "float64 x\nfloat64 y\nfloat64 z\n"
    };
}
macro_rules! vector3 {
    () => {
        "float64 x\nfloat64 y\nfloat64 z\n"
    };
}
macro_rules! quaternion {
    () => {
        "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
    };
}
macro_rules! pose {
    () => {
        "Point position\nQuaternion orientation\n"
    };
}
macro_rules! twist {
    () => {
        "Vector3  linear\nVector3  angular\n"
    };
}
macro_rules! color {
    () => {
        "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n"
    };
}
macro_rules! pose_stamped {
    () => {
        "Header header\nPose pose\n"
    };
}

ros_msg!(
    Header,
    "std_msgs/Header",
    "2176decaecbce78abc3b96ef049fabed",
    header!()
);
ros_msg!(
    Twist,
    "geometry_msgs/Twist",
    "9f195f881246fdfa2798d1d3eebca84a",
    full_def!(twist!(), "geometry_msgs/Vector3" => vector3!())
);
ros_msg!(
    TwistStamped,
    "geometry_msgs/TwistStamped",
    "98d34b0043a2093cf9d9345ab6eef12e",
    full_def!(
        "Header header\nTwist twist\n",
        "std_msgs/Header" => header!(),
        "geometry_msgs/Twist" => twist!(),
        "geometry_msgs/Vector3" => vector3!(),
    )
);
ros_msg!(
    PoseStamped,
    "geometry_msgs/PoseStamped",
    "d3812c3cbc69362b77dc0b19b345f8f5",
    full_def!(
        pose_stamped!(),
        "std_msgs/Header" => header!(),
        "geometry_msgs/Pose" => pose!(),
        "geometry_msgs/Point" => point!(),
        "geometry_msgs/Quaternion" => quaternion!(),
    )
);
ros_msg!(
    Odometry,
    "nav_msgs/Odometry",
    "cd5e73d190d741a2f92e81eda573aca7",
    full_def!(
        "Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
        "std_msgs/Header" => header!(),
        "geometry_msgs/PoseWithCovariance" => "Pose pose\nfloat64[36] covariance\n",
        "geometry_msgs/Pose" => pose!(),
        "geometry_msgs/Point" => point!(),
        "geometry_msgs/Quaternion" => quaternion!(),
        "geometry_msgs/TwistWithCovariance" => "Twist twist\nfloat64[36] covariance\n",
        "geometry_msgs/Twist" => twist!(),
        "geometry_msgs/Vector3" => vector3!(),
    )
);
ros_msg!(
    Path,
    "nav_msgs/Path",
    "6227e2b7e9cce15051f669a5e197bbf7",
    full_def!(
        "Header header\ngeometry_msgs/PoseStamped[] poses\n",
        "std_msgs/Header" => header!(),
        "geometry_msgs/PoseStamped" => pose_stamped!(),
        "geometry_msgs/Pose" => pose!(),
        "geometry_msgs/Point" => point!(),
        "geometry_msgs/Quaternion" => quaternion!(),
    )
);
ros_msg!(
    LaserScan,
    "sensor_msgs/LaserScan",
    "90c7ef2dc6895d81024acba2ac42f369",
    full_def!(
        "Header header\nfloat32 angle_min\nfloat32 angle_max\nfloat32 angle_increment\nfloat32 time_increment\nfloat32 scan_time\nfloat32 range_min\nfloat32 range_max\nfloat32[] ranges\nfloat32[] intensities\n",
        "std_msgs/Header" => header!(),
    )
);
ros_msg!(
    TFMessage,
    "tf2_msgs/TFMessage",
    "94810edda583a504dfda3829e70d7eec",
    full_def!(
        "geometry_msgs/TransformStamped[] transforms\n",
        "geometry_msgs/TransformStamped" => "Header header\nstring child_frame_id\nTransform transform\n",
        "std_msgs/Header" => header!(),
        "geometry_msgs/Transform" => "Vector3 translation\nQuaternion rotation\n",
        "geometry_msgs/Vector3" => vector3!(),
        "geometry_msgs/Quaternion" => quaternion!(),
    )
);
ros_msg!(
    Clock,
    "rosgraph_msgs/Clock",
    "a9c97c1d230cfc112e270351a944ee47",
    "time clock\n"
);
ros_msg!(
    MarkerArray,
    "visualization_msgs/MarkerArray",
    "d155b9ce5188fbaf89745847fd5882d7",
    full_def!(
        "Marker[] markers\n",
        "visualization_msgs/Marker" => "uint8 ARROW=0\nuint8 CUBE=1\nuint8 SPHERE=2\nuint8 CYLINDER=3\nuint8 LINE_STRIP=4\nuint8 LINE_LIST=5\nuint8 CUBE_LIST=6\nuint8 SPHERE_LIST=7\nuint8 POINTS=8\nuint8 TEXT_VIEW_FACING=9\nuint8 MESH_RESOURCE=10\nuint8 TRIANGLE_LIST=11\nuint8 ADD=0\nuint8 MODIFY=0\nuint8 DELETE=2\nuint8 DELETEALL=3\nHeader header\nstring ns\nint32 id\nint32 type\nint32 action\ngeometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\nduration lifetime\nbool frame_locked\ngeometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\nstring text\nstring mesh_resource\nbool mesh_use_embedded_materials\n",
        "std_msgs/Header" => header!(),
        "geometry_msgs/Pose" => pose!(),
        "geometry_msgs/Point" => point!(),
        "geometry_msgs/Quaternion" => quaternion!(),
        "geometry_msgs/Vector3" => vector3!(),
        "std_msgs/ColorRGBA" => color!(),
    )
);

/// Type name, MD5 sum and full definition of a message type.
pub fn describe<T: RosMsg>() -> (&'static str, &'static str, &'static str) {
    (T::NAME, T::MD5, T::DEFINITION)
}

/// ROS 1 serialisation of a message, without the length prefix a TCPROS frame adds (what a
/// bag or an MCAP `ros1` message holds).
pub fn to_bytes<T: Serialize>(msg: &T) -> Vec<u8> {
    roslibrust_serde_rosmsg::to_vec_skip_length(msg)
        .expect("ROS 1 serialisation cannot fail for these types")
}

/// Parses ROS 1 bytes (no length prefix) as a `T`.
pub fn from_bytes<T: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<T, MsgError> {
    roslibrust_serde_rosmsg::from_slice_known_length(bytes, bytes.len() as u32)
        .map_err(|e| MsgError(e.to_string()))
}
