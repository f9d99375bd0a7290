//! The ROS 1 message types: the project's one set, in `lflh-msgs` (with roslibrust's message
//! trait implemented, for the node and the bridge).

pub use lflh_msgs::*;
