//! The planner side of a simulator over ROS, whatever the middleware: the episode loop calls
//! a [`SimPlanner`] as its planner, which publishes what a robot would and waits for (lock-step)
//! or takes (real time) the commands that come back. The ROS 1 bridge and the ROS 2 simulator
//! differ only in their [`SimLink`]: how a scan and a control step are published and how
//! commands arrive.

use lflh_core::Twist;
use lflh_core::lidar::Scan;
use lflh_planners::{LocalPlanner, Observation};
use std::time::{Duration, Instant};

/// A command as it came from the planner's side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Received {
    /// An unstamped command (`Twist`), when it arrived.
    Plain(Instant, Twist),
    /// A stamped command (`TwistStamped`) and its stamp (ns).
    Stamped(u64, Twist),
    /// Nothing within the wait.
    Timeout,
    /// The subscription ended.
    Closed,
}

/// The next command from `rx` (where a link's subscription task forwards what arrives),
/// waiting at most `wait`: what [`SimLink::recv`] returns for a channel.
pub fn recv_from(rx: &std::sync::mpsc::Receiver<Received>, wait: Duration) -> Received {
    use std::sync::mpsc::RecvTimeoutError;
    match rx.recv_timeout(wait) {
        Ok(r) => r,
        Err(RecvTimeoutError::Timeout) => Received::Timeout,
        Err(RecvTimeoutError::Disconnected) => Received::Closed,
    }
}

/// How a simulator publishes to a planner and hears back from it.
pub trait SimLink {
    /// Publishes a scan (taken at `scan.stamp` simulated seconds).
    fn send_scan(&mut self, scan: &Scan);
    /// Publishes a control step (clock, TF, odometry); returns the stamp (ns) an answer must
    /// reach in lock-step.
    fn send_step(&mut self, obs: &Observation) -> u64;
    /// Publishes the last step's scan and odometry again (lock-step, no answer yet).
    fn resend(&mut self);
    /// The next command, waiting at most `wait`.
    fn recv(&mut self, wait: Duration) -> Received;
    /// The command topic, for messages.
    fn cmd_topic(&self) -> &str;
}

/// How the simulator paces itself against the planner.
#[derive(Debug, Clone, Copy)]
pub struct Pacing {
    /// Lock-step instead of real time.
    pub lockstep: bool,
    /// Real time: simulated seconds per wall second.
    pub speed: f64,
    /// Lock-step: re-send a step's scan and odometry after this long without an answer (s).
    pub resend_after: f64,
    /// Lock-step: give up after this long without an answer (s).
    pub give_up_after: f64,
    /// Real time: stop the robot when no command has come for this long (s).
    pub cmd_timeout: f64,
}

/// The planner the episode loop sees: the far side of `L`.
pub struct SimPlanner<L> {
    /// The middleware.
    pub link: L,
    pacing: Pacing,
    wall_start: Instant,
    latest: Option<(Instant, Twist)>,
    /// Why the episode could not go on (no answer, the subscription ended); the loop then
    /// only runs out, with the robot stopped.
    pub failure: Option<String>,
    /// Control steps published.
    pub control_steps: u64,
    /// Lock-step: each step's time from publication to answer (s).
    pub round_trips: Vec<f64>,
}

impl<L: SimLink> SimPlanner<L> {
    /// A planner side over `link`, its wall clock starting now.
    pub fn new(link: L, pacing: Pacing) -> SimPlanner<L> {
        SimPlanner {
            link,
            pacing,
            wall_start: Instant::now(),
            latest: None,
            failure: None,
            control_steps: 0,
            round_trips: Vec::new(),
        }
    }

    fn pace(&self, t: f64) {
        if self.pacing.lockstep {
            return;
        }
        let due = self.wall_start + Duration::from_secs_f64(t / self.pacing.speed);
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
    }
}

impl<L: SimLink + Send> LocalPlanner for SimPlanner<L> {
    fn name(&self) -> &str {
        "ros"
    }

    fn on_scan(&mut self, scan: &Scan) {
        if self.failure.is_some() {
            // The episode only runs out now; flooding the planner helps nobody.
            return;
        }
        self.pace(scan.stamp);
        self.link.send_scan(scan);
    }

    fn plan(&mut self, obs: &Observation) -> Twist {
        if self.failure.is_some() {
            return Twist::ZERO;
        }
        self.pace(obs.time);
        let want = self.link.send_step(obs);
        self.control_steps += 1;
        let p = self.pacing;
        if !p.lockstep {
            loop {
                match self.link.recv(Duration::ZERO) {
                    Received::Plain(at, t) => self.latest = Some((at, t)),
                    Received::Stamped(..) => {}
                    Received::Timeout | Received::Closed => break,
                }
            }
            return match self.latest {
                Some((at, t)) if at.elapsed().as_secs_f64() <= p.cmd_timeout => t,
                _ => Twist::ZERO,
            };
        }
        let started = Instant::now();
        let mut resend_at = started + Duration::from_secs_f64(p.resend_after);
        loop {
            let wait = resend_at.saturating_duration_since(Instant::now());
            match self.link.recv(wait) {
                // An answer is stamped with the step's odometry (or, from a stack on
                // simulated time, with the clock, which is the step's time, or a little
                // later). Not seconds later: a late answer from an episode whose clock ran
                // ahead of this one's (each episode's starts earlier) answers nothing here.
                Received::Stamped(ns, t) if ns >= want && ns < want + 1_000_000_000 => {
                    self.round_trips.push(started.elapsed().as_secs_f64());
                    return t;
                }
                Received::Stamped(..) | Received::Plain(..) => continue,
                Received::Timeout => {
                    if started.elapsed().as_secs_f64() >= p.give_up_after {
                        self.failure = Some(format!(
                            "no command on {} answered the odometry at t = {:.2} s within {:.1} s (is the planner running, with the odometry trigger, stamping its commands with the odometry they answer?)",
                            self.link.cmd_topic(),
                            obs.time,
                            p.give_up_after
                        ));
                        return Twist::ZERO;
                    }
                    self.link.resend();
                    resend_at = Instant::now() + Duration::from_secs_f64(p.resend_after);
                }
                Received::Closed => {
                    self.failure = Some(format!(
                        "the subscription to {} ended",
                        self.link.cmd_topic()
                    ));
                    return Twist::ZERO;
                }
            }
        }
    }
}

/// Shows the obstacles (as markers, through `publish`, every 0.1 simulated s) while an
/// episode runs, and passes everything on to the caller's observer.
pub struct LiveMarkers<'b, F> {
    publish: F,
    epoch: crate::msgs::Time,
    frame: String,
    next: f64,
    scene: lflh_core::Scene,
    inner: Option<&'b mut dyn lflh_sim::episode::EpisodeObserver>,
}

impl<'b, F: FnMut(crate::msgs::MarkerArray)> LiveMarkers<'b, F> {
    /// Markers in `frame`, stamped `epoch` + simulated time, through `publish`; then `inner`.
    pub fn new(
        epoch: crate::msgs::Time,
        frame: &str,
        publish: F,
        inner: Option<&'b mut dyn lflh_sim::episode::EpisodeObserver>,
    ) -> Self {
        LiveMarkers {
            publish,
            epoch,
            frame: frame.to_string(),
            next: 0.0,
            scene: Default::default(),
            inner,
        }
    }
}

impl<F: FnMut(crate::msgs::MarkerArray)> lflh_sim::episode::EpisodeObserver for LiveMarkers<'_, F> {
    fn on_step(
        &mut self,
        time: f64,
        robot: &lflh_core::RobotState,
        world: &lflh_sim::world::World,
        cmd: Twist,
    ) {
        if time >= self.next - 1e-9 {
            self.next += 0.1;
            let h = crate::convert::header(self.epoch, time, &self.frame);
            let m = crate::record::obstacle_markers(world, h, &mut self.scene);
            (self.publish)(m);
        }
        if let Some(o) = self.inner.as_deref_mut() {
            o.on_step(time, robot, world, cmd);
        }
    }

    fn on_scan(&mut self, scan: &Scan, robot: &lflh_core::RobotState) {
        if let Some(o) = self.inner.as_deref_mut() {
            o.on_scan(scan, robot);
        }
    }

    fn finish(
        &mut self,
        row: &lflh_sim::suite::EpisodeRow,
        result: &lflh_sim::episode::EpisodeResult,
    ) -> Result<(), lflh_sim::SimError> {
        match self.inner.as_deref_mut() {
            Some(o) => o.finish(row, result),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::VecDeque;

    /// Answers from a queue; counts re-sends.
    struct Fake(VecDeque<Received>, usize);

    impl SimLink for Fake {
        fn send_scan(&mut self, _: &Scan) {}
        fn send_step(&mut self, _: &Observation) -> u64 {
            1_000_000_000_000
        }
        fn resend(&mut self) {
            self.1 += 1;
        }
        fn recv(&mut self, _: Duration) -> Received {
            self.0.pop_front().unwrap_or(Received::Timeout)
        }
        fn cmd_topic(&self) -> &str {
            "cmd_vel"
        }
    }

    fn lockstep(answers: Vec<Received>) -> (Twist, SimPlanner<Fake>) {
        let mut p = SimPlanner::new(
            Fake(answers.into(), 0),
            Pacing {
                lockstep: true,
                speed: 1.0,
                resend_after: 0.001,
                give_up_after: 0.05,
                cmd_timeout: 0.5,
            },
        );
        let scan = Scan::empty(&lflh_core::LidarSpec::default());
        let obs = Observation {
            time: 0.0,
            scan: &scan,
            odom: Default::default(),
            global_path: &[],
            goal: lflh_core::Vec2::new(1.0, 0.0),
        };
        (p.plan(&obs), p)
    }

    #[test]
    fn only_an_answer_stamped_at_the_step_answers_it() {
        let (a, b, c) = (
            Twist::new(0.1, 0.0),
            Twist::new(0.2, 0.0),
            Twist::new(0.3, 0.0),
        );
        let want = 1_000_000_000_000;
        let (got, p) = lockstep(vec![
            // From the episode before, whose clock ran 10,000 s ahead.
            Received::Stamped(want + 10_000_000_000_000, a),
            // An answer to an earlier step.
            Received::Stamped(want - 50_000_000, b),
            Received::Timeout,
            Received::Stamped(want, c),
        ]);
        assert_eq!(got, c);
        assert_eq!(
            (p.link.1, p.round_trips.len()),
            (1, 1),
            "one re-send, one answer"
        );
        // Nothing answers: the planner gives up with the reason, and the robot stops.
        let (got, p) = lockstep(vec![]);
        assert_eq!(got, Twist::ZERO);
        assert!(p.failure.unwrap().contains("answered the odometry"));
    }
}
