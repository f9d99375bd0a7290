//! `lflh-ros2`: Dyna-LfLH on ROS 2 (Jazzy; Humble-era stacks through the unstamped command
//! option).
//!
//! - [`node`]: the local-planner node (`dyna-lflh ros2 plan`): scan, odometry, a global plan
//!   or a goal in, `geometry_msgs/TwistStamped` (or `Twist`) out, markers of the chosen
//!   trajectory and the safety layer's verdict; the node's logic is `lflh-ros`'s
//!   [`NodeCore`](lflh_ros::node::NodeCore), shared with the ROS 1 node;
//! - [`sim`]: the simulator over ROS 2 (`dyna-lflh ros2 sim`): DynaBARN, the arena or random
//!   fields published as a robot would be (`/clock`, scan, odometry, TF, obstacle markers,
//!   the global path), driven by any ROS 2 stack's commands, lock-stepped with simulated
//!   time or in real time, writing `eval`'s `episodes.csv` and `summary.json`;
//! - [`bench`]: the node's latency over DDS, measured against the simulator;
//! - [`tf`]: the planar transform tree the node reads from `/tf` and `/tf_static`.
//!
//! ROS 2 communication goes through `ros2-client`, a ROS 2 client over RustDDS, a DDS
//! implementation in Rust: nothing of a ROS 2 installation is needed to build or run, and it
//! interoperates with Fast DDS (ROS 2's default middleware) on the wire. The message types
//! are `lflh_msgs::ros2`.
#![warn(missing_docs)]

pub mod bench;
pub mod node;
pub mod params;
pub mod sim;
pub mod tf;

use anyhow::{Context as _, Result};
use lflh_msgs::ros2::Ros2Msg;
use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, NodeOptions, QosProfile};
use ros2_client::{
    Publisher, Subscription,
    qos::{Durability, History, WhenFull},
};
use serde::Serialize;
use serde::de::DeserializeOwned;

/// Where the DDS participant talks: the ROS 2 domain and whether only this host.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DdsConfig {
    /// `ROS_DOMAIN_ID` (0–232).
    pub domain_id: u16,
    /// Discovery and traffic on the loopback interface only (`ROS_LOCALHOST_ONLY=1`, or
    /// `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST` as Jazzy calls it).
    pub localhost_only: bool,
}

impl DdsConfig {
    /// The settings ROS 2's environment variables give (`ROS_DOMAIN_ID`,
    /// `ROS_LOCALHOST_ONLY`, `ROS_AUTOMATIC_DISCOVERY_RANGE`), or why they are unusable.
    pub fn from_env() -> Result<DdsConfig> {
        let domain_id = match std::env::var("ROS_DOMAIN_ID") {
            Ok(s) if !s.trim().is_empty() => s
                .trim()
                .parse::<u16>()
                .ok()
                .filter(|d| *d <= 232)
                .with_context(|| format!("ROS_DOMAIN_ID must be 0 … 232 (got `{s}`)"))?,
            _ => 0,
        };
        let localhost_only = std::env::var("ROS_LOCALHOST_ONLY").is_ok_and(|v| v.trim() == "1")
            || std::env::var("ROS_AUTOMATIC_DISCOVERY_RANGE")
                .is_ok_and(|v| v.trim().eq_ignore_ascii_case("LOCALHOST"));
        Ok(DdsConfig {
            domain_id,
            localhost_only,
        })
    }

    /// A ROS 2 context (one DDS participant) with these settings.
    pub fn context(&self) -> Result<Context> {
        let mut b = ros2_client::dds::rustdds::DomainParticipantBuilder::new(self.domain_id);
        if self.localhost_only {
            b = b
                .with_only_networks([std::net::Ipv4Addr::LOCALHOST])
                .same_host_loopback(true);
        }
        let dp = b
            .build()
            .with_context(|| format!("cannot join DDS domain {}", self.domain_id))?;
        Context::from_domain_participant(dp).context("cannot start the ROS 2 context")
    }
}

/// A node named `name` (a `/namespace/name` path, or a bare name in the root namespace).
pub fn make_node(ctx: &Context, name: &str, options: NodeOptions) -> Result<Node> {
    let (ns, base) = match name.rsplit_once('/') {
        Some(("", b)) => ("/", b),
        Some((ns, b)) => (ns, b),
        None => ("/", name),
    };
    let node_name =
        NodeName::new(ns, base).map_err(|e| anyhow::anyhow!("node name `{name}`: {e:?}"))?;
    ctx.new_node(node_name, options.enable_rosout(true))
        .map_err(|e| anyhow::anyhow!("cannot create ROS 2 node `{name}`: {e:?}"))
}

/// QoS of sensor streams (`rclcpp::SensorDataQoS`): best effort, volatile, the last 5.
pub const SENSOR_QOS: QosProfile = QosProfile::subscription_default()
    .reliability_best_effort()
    .history(History::KeepLast { depth: 5 });

/// QoS of ordinary topics (ROS 2's default): reliable, volatile, the last 10.
pub const DEFAULT_QOS: QosProfile = QosProfile::subscription_default()
    .reliability_reliable(WhenFull::Wait(std::time::Duration::from_millis(100)))
    .history(History::KeepLast { depth: 10 });

/// QoS of latched topics (`/tf_static`, a global plan published once): reliable and kept
/// for late joiners.
pub const LATCHED_QOS: QosProfile = DEFAULT_QOS
    .durability(Durability::TransientLocal)
    .history(History::KeepLast { depth: 1 });

/// `topic` resolved in `node`'s namespace (a relative name is put under it; `~` names are
/// not supported).
pub fn absolute(node: &Node, topic: &str) -> String {
    if topic.starts_with('/') {
        topic.to_string()
    } else {
        let ns = node.namespace().trim_end_matches('/');
        format!("{ns}/{topic}")
    }
}

fn topic_of<T: Ros2Msg>(
    node: &mut Node,
    name: &str,
    qos: &QosProfile,
) -> Result<ros2_client::dds::rustdds::Topic> {
    // Resolved here: the client library would put a root-namespace node's relative names at
    // `rt//name`, which no other ROS 2 node reads.
    let name = &absolute(node, name);
    let n = Name::parse(name).map_err(|e| anyhow::anyhow!("topic name `{name}`: {e:?}"))?;
    node.create_topic(&n, MessageTypeName::new(T::PACKAGE, T::NAME), qos)
        .map_err(|e| anyhow::anyhow!("cannot create topic `{name}`: {e:?}"))
}

/// A publisher of `T` on `name` with `qos`.
pub fn publisher<T: Ros2Msg + Serialize>(
    node: &mut Node,
    name: &str,
    qos: QosProfile,
) -> Result<Publisher<T>> {
    let t = topic_of::<T>(node, name, &qos)?;
    node.create_publisher::<T>(&t, Some(qos))
        .map_err(|e| anyhow::anyhow!("cannot publish on `{name}`: {e:?}"))
}

/// A subscription to `T` on `name` with `qos`.
pub fn subscription<T: Ros2Msg + DeserializeOwned + 'static>(
    node: &mut Node,
    name: &str,
    qos: QosProfile,
) -> Result<Subscription<T>> {
    let t = topic_of::<T>(node, name, &qos)?;
    node.create_subscription::<T>(&t, Some(qos))
        .map_err(|e| anyhow::anyhow!("cannot subscribe to `{name}`: {e:?}"))
}

/// Nanoseconds of a ROS 2 stamp (zero before the epoch, where the messages here have none).
pub fn stamp_ns(t: lflh_msgs::ros2::Time) -> u64 {
    t.to_nanos().unwrap_or(0)
}

/// A future that resolves on SIGINT or SIGTERM (Ctrl-C, `ros2 launch` shutting down, a
/// service manager stopping the node); one per process.
pub fn on_interrupt() -> Result<impl std::future::Future<Output = ()>> {
    let (tx, rx) = smol::channel::bounded::<()>(1);
    ctrlc::set_handler(move || {
        let _ = tx.try_send(());
    })
    .context("cannot install the SIGINT/SIGTERM handler")?;
    Ok(async move {
        let _ = rx.recv().await;
        log::info!("interrupted");
    })
}
