//! The dyna-lflh configuration: every number a user may want to change, with embedded
//! defaults, as one TOML document with a section per stage.
//!
//! `dyna-lflh config show` prints the defaults; a file passed with `--config` only needs the
//! keys it changes. Unknown keys are errors (a typo must not silently fall back to a default),
//! and [`Config::parse`] validates every section with the library's own checks, so a run never
//! starts on a value that cannot work. A library user builds the same [`Config`] from text and
//! hands its sections to the constructors (which check them again).
#![warn(missing_docs)]

pub mod planners;

use lflh_core::explore::ExploreConfig;
use lflh_core::robot::RobotConfig;
use lflh_io::ImportConfig;
use lflh_planners::dwa::DwaConfig;
use lflh_planners::global::GlobalPlannerConfig;
use lflh_planners::mppi::MppiConfig;
use lflh_planners::straight::StraightConfig;
use lflh_sim::SimConfig;
use lflh_sim::arena::ArenaConfig;
use lflh_sim::dynabarn::DynaBarnTask;
use lflh_sim::random_field::RandomFieldConfig;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Why a configuration was refused: the file (when there is one) and the problem, with the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct ConfigError(pub String);

impl From<lflh_core::InvalidSetting> for ConfigError {
    fn from(e: lflh_core::InvalidSetting) -> Self {
        ConfigError(e.to_string())
    }
}

type Result<T> = std::result::Result<T, ConfigError>;

macro_rules! bail {
    ($($t:tt)*) => {
        return Err(ConfigError(format!($($t)*)))
    };
}

/// The `[recording]` section: open-space recordings.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordingConfig {
    /// `data generate`: the random command process and the physics step.
    pub generate: ExploreConfig,
    /// `data import`: topics, the gap limit and the clock.
    pub import: ImportConfig,
}

impl RecordingConfig {
    /// Checks the values (the generator's against the robot's limits).
    pub fn validate(
        &self,
        robot: &RobotConfig,
    ) -> std::result::Result<(), lflh_core::InvalidSetting> {
        self.generate
            .validate(robot)
            .map_err(|e| e.within("recording.generate"))?;
        self.import
            .validate()
            .map_err(|e| e.within("recording.import"))?;
        Ok(())
    }
}

/// Parameters of every planner, by name.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannersConfig {
    /// The `straight` reference planner.
    pub straight: StraightConfig,
    /// DWA (TrajectoryPlannerROS with `dwa: true`).
    pub dwa: DwaConfig,
    /// Log-MPPI and plain MPPI.
    pub mppi: MppiConfig,
    /// The privileged expert of behaviour cloning.
    pub expert: lflh_planners::expert::ExpertConfig,
    /// Learned planners (`dyna-lflh:DIR`, `lflh:DIR`, `bc:DIR`): goal, safety check, recovery.
    pub learned: lflh_learn::planner::deploy::DeployConfig,
    /// The privileged `risk-oracle` diagnostic: the risk head's choice on the true labels.
    pub risk_oracle: lflh_learn::planner::oracle::RiskOracleConfig,
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Robot, LiDAR and simulation rates.
    pub sim: SimConfig,
    /// The DynaBARN task.
    pub dynabarn: DynaBarnTask,
    /// The Roomba arena.
    pub arena: ArenaConfig,
    /// Random dynamic fields.
    pub field: RandomFieldConfig,
    /// The validation suite's generated DynaBARN-style worlds.
    pub dynagen: lflh_sim::dynagen::DynaGenConfig,
    /// The static BARN task (`--suite barn`): the BARN Challenge harness's start, goal, clock
    /// and timeout.
    pub barn: lflh_sim::barn::BarnTask,
    /// The global planner on the static map (what every local planner follows).
    pub global_planner: GlobalPlannerConfig,
    /// Planner parameters.
    pub planners: PlannersConfig,
    /// Open-space recordings: `data generate`'s command process, `data import`'s checks.
    pub recording: RecordingConfig,
    /// The hallucination model and its training (`hallucinate train`).
    pub hallucinate: lflh_learn::halluc::train::HallucConfig,
    /// Drawing obstacle sets from a model (`hallucinate sample`).
    pub sample: lflh_learn::halluc::sample::SampleConfig,
    /// Training the planner network (`planner train`).
    pub planner_train: lflh_learn::planner::train::PlannerTrainConfig,
}

/// The named presets: TOML overlays on the defaults. `paper` restores every setting of the
/// paper-faithful pipeline that the defaults change (the README lists each change with its
/// measured effect); `default` is the defaults themselves.
pub const PRESETS: &[(&str, &str)] = &[
    ("default", ""),
    ("paper", include_str!("../presets/paper.toml")),
];

/// Lays `over` onto `base`, table by table (values of `over` win).
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

impl Config {
    /// Reads a config file (keys it omits keep their defaults, or its preset's) and
    /// validates it.
    pub fn load(path: &Path) -> Result<Config> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ConfigError(format!("cannot read config file {}: {e}", path.display())))?;
        Self::parse(&text)
            .map_err(|e| ConfigError(format!("in config file {}: {e}", path.display())))
    }

    /// The text of a named preset.
    pub fn preset_text(name: &str) -> Result<&'static str> {
        PRESETS
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, t)| *t)
            .ok_or_else(|| {
                let names: Vec<&str> = PRESETS.iter().map(|(n, _)| *n).collect();
                ConfigError(format!(
                    "unknown preset `{name}` (presets: {})",
                    names.join(", ")
                ))
            })
    }

    /// A named preset's configuration.
    pub fn preset(name: &str) -> Result<Config> {
        Self::parse(Self::preset_text(name)?)
            .map_err(|e| ConfigError(format!("in preset {name}: {e}")))
    }

    /// Parses and validates TOML text. A top-level `preset = "NAME"` starts from that preset
    /// instead of the defaults.
    pub fn parse(text: &str) -> Result<Config> {
        let terr = |e: toml::de::Error| ConfigError(e.to_string().trim_end().to_string());
        let mut table: toml::Table = toml::from_str(text).map_err(terr)?;
        if let Some(p) = table.remove("preset") {
            let name = p
                .as_str()
                .ok_or_else(|| ConfigError("`preset` must be a string (a preset's name)".into()))?;
            let mut base: toml::Table = toml::from_str(Self::preset_text(name)?).map_err(terr)?;
            if base.contains_key("preset") {
                bail!("preset {name} names another preset");
            }
            merge(&mut base, table);
            table = base;
        }
        let cfg: Config = toml::Value::Table(table).try_into().map_err(terr)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The defaults, or the file's contents when one is given; `--config paper` (a preset's
    /// name that is not a file) takes the preset.
    pub fn from_arg(path: Option<&Path>) -> Result<Config> {
        match path {
            Some(p) if !p.exists() && PRESETS.iter().any(|(n, _)| Path::new(n) == p) => {
                Config::preset(&p.to_string_lossy())
            }
            Some(p) => Config::load(p),
            None => Ok(Config::default()),
        }
    }

    /// Checks the values that the types cannot.
    pub fn validate(&self) -> Result<()> {
        self.recording.validate(&self.sim.robot)?;
        self.hallucinate.validate()?;
        self.planner_train.validate()?;
        self.sample.broad.validate()?;
        self.sim.step_ratios()?;
        self.barn.validate()?;
        let r = &self.sim.robot;
        for (name, v) in [
            ("sim.robot.max_accel", r.max_accel),
            ("sim.robot.max_alpha", r.max_alpha),
            ("sim.robot.max_speed", r.max_speed),
            ("sim.robot.max_yaw_rate", r.max_yaw_rate),
            ("sim.robot.length", r.length),
            ("sim.robot.width", r.width),
            ("dynabarn.goal_radius", self.dynabarn.goal_radius),
            ("dynabarn.time_limit", self.dynabarn.time_limit),
            ("arena.goal_radius", self.arena.goal_radius),
            ("arena.time_limit", self.arena.time_limit),
            ("arena.roomba.radius", self.arena.roomba.radius),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                bail!("{name} must be a positive number (got {v})");
            }
        }
        let [lo, hi] = self.dynabarn.phase_offset;
        if !(lo.is_finite() && hi.is_finite() && hi >= lo) {
            bail!("dynabarn.phase_offset must be [low, high] with low <= high (got [{lo}, {hi}])");
        }
        // Each library config checks itself; a run never starts on a value that cannot work.
        for check in [
            self.planners.dwa.validate(),
            self.planners.mppi.validate(),
            self.planners.expert.validate(),
            self.planners.risk_oracle.validate(),
            self.planners.learned.validate(),
            self.global_planner.validate(),
            self.field.validate(),
        ] {
            check?;
        }
        let s = &self.arena.roomba;
        if !(s.speed_min >= 0.0 && s.speed_max >= s.speed_min) {
            bail!("arena.roomba.speed_min/speed_max must satisfy 0 <= speed_min <= speed_max");
        }
        Ok(())
    }

    /// The config as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("config serialises")
    }

    /// This config with `key = value` set (`key` a dotted path such as
    /// `planners.dwa.max_vel_x`, `value` TOML, or a bare string), validated. The key must
    /// already exist: a misspelt key is an error naming it, not a silently ignored setting.
    pub fn with_setting(&self, key: &str, value: &str) -> Result<Config> {
        let mut table: toml::Table = toml::from_str(&self.to_toml()).expect("own TOML parses");
        let parts: Vec<&str> = key.split('.').collect();
        let (last, path) = parts.split_last().expect("split gives one part");
        let mut t = &mut table;
        for (i, p) in path.iter().enumerate() {
            t = match t.get_mut(*p) {
                Some(toml::Value::Table(sub)) => sub,
                _ => bail!("no configuration section `{}`", parts[..=i].join(".")),
            };
        }
        let Some(old) = t.get(*last) else {
            bail!("no configuration key `{key}` (see `dyna-lflh config show`)");
        };
        // A value is read as TOML (numbers, booleans, arrays, quoted strings); a bare word
        // for a string key is taken as the string.
        let parsed = toml::from_str::<toml::Table>(&format!("v = {value}"))
            .ok()
            .and_then(|mut t| t.remove("v"));
        let mut new = match (parsed, old) {
            (Some(v), _) => v,
            (None, toml::Value::String(_)) => toml::Value::String(value.to_string()),
            (None, _) => bail!("`{key} = {value}`: not a TOML value"),
        };
        // An integer where a float is wanted is the float.
        if let (toml::Value::Integer(i), toml::Value::Float(_)) = (&new, old) {
            new = toml::Value::Float(*i as f64);
        }
        if std::mem::discriminant(&new) != std::mem::discriminant(old) {
            bail!(
                "`{key} = {value}`: the key takes a {} (now {old})",
                old.type_str()
            );
        }
        t.insert(last.to_string(), new);
        let text = toml::to_string(&table).expect("table serialises");
        Self::parse(&text).map_err(|e| ConfigError(format!("`{key} = {value}`: {e}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_setting_changes_one_key_and_refuses_unknown_keys_and_types() {
        let c = Config::default();
        let d = c.with_setting("planners.dwa.max_vel_x", "0.3").unwrap();
        assert_eq!(d.planners.dwa.max_vel_x, 0.3);
        let mut back = d.clone();
        back.planners.dwa.max_vel_x = c.planners.dwa.max_vel_x;
        assert_eq!(back.to_toml(), c.to_toml(), "only that key changed");
        assert!(c.with_setting("planners.dwa.max_vel_y", "0.3").is_err());
        assert!(c.with_setting("planners.nope.x", "1").is_err());
        assert!(c.with_setting("planners.dwa.max_vel_x", "true").is_err());
        assert!(c.with_setting("planners.dwa.max_vel_x", "-1").is_err());
    }

    #[test]
    fn defaults_round_trip_through_toml() {
        let c = Config::default();
        let back = Config::parse(&c.to_toml()).unwrap();
        assert_eq!(c, back);
    }

    #[test]
    fn partial_files_keep_defaults() {
        let c = Config::parse("[sim.lidar]\nbeams = 360\n").unwrap();
        assert_eq!(c.sim.lidar.beams, 360);
        assert_eq!(c.sim.lidar.range_max, 30.0);
        assert_eq!(c.dynabarn, DynaBarnTask::default());
    }

    #[test]
    fn presets_overlay_the_defaults_and_files_overlay_presets() {
        let paper = Config::preset("paper").unwrap();
        assert_ne!(
            paper,
            Config::default(),
            "the paper preset changes something"
        );
        let c = Config::parse("preset = \"paper\"\n[sim.lidar]\nbeams = 360\n").unwrap();
        assert_eq!(c.sim.lidar.beams, 360);
        assert_eq!(c.planner_train, paper.planner_train);
        assert_eq!(c.sample, paper.sample);
        let e = format!("{:#}", Config::parse("preset = \"nope\"\n").unwrap_err());
        assert!(e.contains("nope") && e.contains("paper"), "{e}");
        assert_eq!(Config::from_arg(Some(Path::new("paper"))).unwrap(), paper);
    }

    #[test]
    fn typos_and_bad_values_are_errors() {
        let e = Config::parse("[sim]\nddt = 0.01\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("ddt"), "{e}");
        let e = format!(
            "{:#}",
            Config::parse("[sim]\ncontrol_rate_hz = 30.0\n").unwrap_err()
        );
        assert!(e.contains("control_rate_hz"), "{e}");
        let e = format!(
            "{:#}",
            Config::parse("[sim.lidar]\nbeams = 1\n").unwrap_err()
        );
        assert!(e.contains("beams"), "{e}");
        for (text, key) in [
            ("[planner_train]\nbins = [1, 5]\n", "planner_train.bins"),
            ("[planner_train]\npool = 0\n", "planner_train.pool"),
            ("[sample.broad]\nblock_mirror = true\n", "block_mirror"),
            ("[sample.broad]\ndetour_deg = 200.0\n", "detour_deg"),
            ("[planner_train]\nlearning_rate = -1.0\n", "learning_rate"),
            ("[planner_train]\nbatch_size = 0\n", "batch_size"),
            ("[planner_train]\nepochs = 0\n", "epochs"),
            (
                "[planner_train.dataset]\nvalidation_fraction = 0.0\n",
                "validation_fraction",
            ),
            (
                "[planner_train.dataset]\nvalidation_fraction = 2.0\n",
                "validation_fraction",
            ),
            ("[planner_train.dataset]\nhistory = 0\n", "history"),
            (
                "[planner_train.dataset]\nscan_rate_hz = 0.0\n",
                "scan_rate_hz",
            ),
            // Values that crashed, hung or exhausted memory in a run before they were checked.
            (
                "[planners.learned]\nv_max = -1.0\n",
                "planners.learned.v_max",
            ),
            (
                "[planners.mppi]\nv_min = 1.0\nv_max = -1.0\n",
                "planners.mppi.v_min",
            ),
            ("[planners.expert]\ndt = 0.0\n", "planners.expert.dt"),
            (
                "[planners.dwa]\nsim_granularity = 0.0\n",
                "planners.dwa.sim_granularity",
            ),
            (
                "[planners.dwa]\nsim_granularity = 0.00001\nangular_sim_granularity = 0.00001\n",
                "planners.dwa.sim_granularity",
            ),
            (
                "[planners.learned]\nrollout_dt = 0.0\n",
                "planners.learned.rollout_dt",
            ),
            ("[sim.lidar]\nbeams = 100000000\n", "lidar.beams"),
            (
                "[global_planner]\nresolution = 1e-6\n",
                "global_planner.resolution",
            ),
            ("[planners.mppi]\nsamples = 0\n", "planners.mppi.samples"),
            (
                "[planners.dwa.costmap]\nresolution = 0.0001\n",
                "planners.dwa.costmap.resolution",
            ),
        ] {
            let e = format!("{:#}", Config::parse(text).unwrap_err());
            assert!(e.contains(key), "{text}: {e}");
        }
        // The options themselves parse.
        let c = Config::parse(
            "[planner_train]\nbins = [6, 13]\nencoder = \"patches\"\n[planner_train.dataset]\nrisk_bins = [0, 0]\n[sample]\nproposal = \"detour\"\n[sample.broad]\nblock_mirror = true\nobstacles = 2\n",
        )
        .unwrap();
        assert_eq!(c.planner_train.bins, [6, 13]);
        // The categorical head and the risk head (the default) are one or the other.
        let e = format!(
            "{:#}",
            Config::parse("[planner_train]\nbins = [6, 13]\n").unwrap_err()
        );
        assert!(e.contains("risk_bins"), "{e}");
    }
}
