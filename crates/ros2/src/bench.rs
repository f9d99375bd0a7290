//! The node's latency over DDS, measured: the planner node and the simulator in one process,
//! each its own DDS participant, talking only over the loopback interface, lock-stepped for at
//! least a given number of control cycles (`dyna-lflh bench ros2`).

use crate::DdsConfig;
use crate::node::{PlanNodeConfig, run_plan_node};
use crate::sim::{Ros2Sim, Ros2SimConfig};
use anyhow::{Result, anyhow};
use lflh_ros::node::{LatencyStats, NodeCore};
use lflh_sim::episode::SimConfig;
use lflh_sim::suite::{EpisodeSpec, Suite};
use std::time::Instant;

/// What [`latency`] measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LatencyBench {
    /// The planner's name.
    pub planner: String,
    /// Control cycles run.
    pub cycles: u64,
    /// Episodes run.
    pub episodes: usize,
    /// From a scan's arrival at the node to the publication of the command planned on it
    /// (the node's own clock; the figure the ROS 1 node reports too).
    pub scan_to_command: LatencyStats,
    /// From the simulator publishing a step's odometry to its receiving the answer: DDS both
    /// ways and the planner.
    pub round_trip: LatencyStats,
    /// Wall-clock seconds.
    pub wall_s: f64,
}

/// Runs `core` as the node against the simulator on `specs` (repeated as needed) of `suite`
/// until at least `cycles` control cycles have run; the node must use the odometry trigger
/// and reliable inputs (lock-step).
pub fn latency(
    dds: &DdsConfig,
    core: NodeCore,
    suite: &Suite,
    specs: &[EpisodeSpec],
    sim: &SimConfig,
    cycles: u64,
) -> Result<LatencyBench> {
    if specs.is_empty() {
        return Err(anyhow!("no episodes to run"));
    }
    let planner = core.planner_name().to_string();
    let (stop_tx, stop_rx) = smol::channel::bounded::<()>(1);
    let node_cfg = PlanNodeConfig {
        name: "dyna_lflh_bench".into(),
        reliable_inputs: true,
        markers: false,
        lidar_mount: Some(lflh_core::Pose2::new(
            sim.lidar.mount_x,
            sim.lidar.mount_y,
            0.0,
        )),
        ..PlanNodeConfig::default()
    };
    let node_dds = *dds;
    let node = std::thread::spawn(move || {
        run_plan_node(&node_dds, node_cfg, core, async move {
            let _ = stop_rx.recv().await;
        })
    });
    let result = (|| -> Result<(u64, usize, Vec<f64>, f64)> {
        let mut s = Ros2Sim::connect(
            dds,
            Ros2SimConfig {
                name: "dyna_lflh_bench_sim".into(),
                lockstep: true,
                ..Ros2SimConfig::default()
            },
        )?;
        s.wait_for_planner()?;
        let started = Instant::now();
        let (mut done, mut episodes, mut trips) = (0u64, 0usize, Vec::new());
        for spec in specs.iter().cycle() {
            if done >= cycles {
                break;
            }
            let e = s.run_episode(suite, *spec, sim, 0, None)?;
            done += e.control_steps;
            episodes += 1;
            trips.extend(e.round_trips);
        }
        Ok((done, episodes, trips, started.elapsed().as_secs_f64()))
    })();
    let _ = stop_tx.try_send(());
    let run = node
        .join()
        .map_err(|_| anyhow!("the node's thread panicked"))??;
    let (done, episodes, mut trips, wall_s) = result?;
    Ok(LatencyBench {
        planner,
        cycles: done,
        episodes,
        scan_to_command: run.latency,
        round_trip: LatencyStats::of(&mut trips, 0),
        wall_s,
    })
}
