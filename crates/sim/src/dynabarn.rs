//! DynaBARN: Gazebo world files, the keyframe trajectories of their obstacle plugins, and
//! the benchmark task.
//!
//! A world file lists obstacle models, each a cylinder driven by a compiled Gazebo plugin
//! (`<plugin filename='easylibobs_131.so'/>`); the plugins' keyframes have been extracted into
//! `obstacle_keyframes.csv`. Walls are static box models. The task (from the official BARN
//! harness): start at (11, 0) facing −x outside the open side, reach within 1 m of (−9, 0)
//! before 100 s without contact. Obstacles run on the world clock from load time, which the
//! harness does not control, so each trial draws one clock offset T₀ shared by all obstacles.

use crate::error::{LoadError, read_text};
use crate::sdf::{self, Element};
use crate::world::{Task, Tier, World, static_global_path};
use lflh_core::field::{ObstacleField, ScriptedDisc};
use lflh_core::motion::{KeyframeTrajectory, Motion};
use lflh_core::{Aabb, Circle, Pose2, Segment, Vec2};
use lflh_planners::global::GlobalPlannerConfig;
use rand::RngExt;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// One plugin's trajectory.
#[derive(Debug, Clone)]
pub struct PluginTrajectory {
    /// `easy`, `medium` or `hard` (the generator batch).
    pub difficulty: String,
    /// The keyframes.
    pub traj: Arc<KeyframeTrajectory>,
}

/// All plugin trajectories of `obstacle_keyframes.csv`, by plugin name (file name without
/// `.so`).
#[derive(Debug, Clone)]
pub struct KeyframeLibrary {
    /// Where it was read from.
    pub path: PathBuf,
    plugins: HashMap<String, PluginTrajectory>,
}

impl KeyframeLibrary {
    /// Reads `plugin,difficulty,period_s,k,t_s,x_m,y_m` rows, checking that each plugin's
    /// rows are consecutive with k = 0, 1, …, that times rise, and that the period equals the
    /// last keyframe time.
    pub fn load(path: &Path) -> Result<Self, LoadError> {
        Self::parse(&read_text(path)?, path)
    }

    /// A library with no plugins (for worlds whose cylinders do not move, such as BARN's).
    pub fn empty() -> Self {
        KeyframeLibrary {
            path: PathBuf::from("(no keyframes)"),
            plugins: HashMap::new(),
        }
    }

    /// [`KeyframeLibrary::load`] on text already read; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, LoadError> {
        let rows = table_rows(text, path, "plugin,difficulty,period_s,k,t_s,x_m,y_m", 7)?;
        struct Pending {
            name: String,
            difficulty: String,
            period: f64,
            line: usize,
            frames: Vec<(f64, Vec2)>,
        }
        let mut plugins = HashMap::new();
        let mut cur: Option<Pending> = None;
        let finish = |p: Pending,
                      plugins: &mut HashMap<String, PluginTrajectory>|
         -> Result<(), LoadError> {
            let traj = KeyframeTrajectory::new(&p.frames)
                .map_err(|e| LoadError::at(path, p.line, format!("plugin {}: {e}", p.name)))?;
            if (traj.period() - p.period).abs() > 1e-9 {
                return Err(LoadError::at(
                    path,
                    p.line,
                    format!(
                        "plugin {}: period_s {} differs from the last keyframe time {}",
                        p.name,
                        p.period,
                        traj.period()
                    ),
                ));
            }
            if plugins
                .insert(
                    p.name.clone(),
                    PluginTrajectory {
                        difficulty: p.difficulty,
                        traj: Arc::new(traj),
                    },
                )
                .is_some()
            {
                return Err(LoadError::at(
                    path,
                    p.line,
                    format!("plugin {} appears in two separate runs of rows", p.name),
                ));
            }
            Ok(())
        };
        for f in rows {
            let ln = f.line;
            let num = |i: usize, what: &str| csv_coordinate(f.get(i), what, path, ln);
            let k: usize = f.get(3).parse().map_err(|_| {
                LoadError::at(path, ln, format!("k `{}` is not an index", f.get(3)))
            })?;
            let (period, t, x, y) = (
                num(2, "period_s")?,
                num(4, "t_s")?,
                num(5, "x_m")?,
                num(6, "y_m")?,
            );
            let name = f.get(0);
            if cur.as_ref().is_some_and(|p| p.name != name) {
                finish(cur.take().expect("pending"), &mut plugins)?;
            }
            let p = cur.get_or_insert_with(|| Pending {
                name: name.to_string(),
                difficulty: f.get(1).to_string(),
                period,
                line: ln,
                frames: Vec::new(),
            });
            if k != p.frames.len() {
                return Err(LoadError::at(
                    path,
                    ln,
                    format!("plugin {name}: expected k = {}, found {k}", p.frames.len()),
                ));
            }
            p.frames.push((t, Vec2::new(x, y)));
        }
        if let Some(p) = cur {
            finish(p, &mut plugins)?;
        }
        if plugins.is_empty() {
            return Err(LoadError::new(path, "no keyframe rows"));
        }
        Ok(KeyframeLibrary {
            path: path.to_path_buf(),
            plugins,
        })
    }

    /// The trajectory of a plugin.
    pub fn get(&self, plugin: &str) -> Option<&PluginTrajectory> {
        self.plugins.get(plugin)
    }

    /// Every plugin with its trajectory, in no particular order.
    pub fn plugins(&self) -> impl Iterator<Item = (&str, &PluginTrajectory)> {
        self.plugins.iter().map(|(k, v)| (k.as_str(), v))
    }

    /// Number of plugins.
    pub fn len(&self) -> usize {
        self.plugins.len()
    }

    /// True when no plugin was loaded.
    pub fn is_empty(&self) -> bool {
        self.plugins.is_empty()
    }
}

/// An obstacle of a world file.
#[derive(Debug, Clone)]
pub enum WorldObstacle {
    /// A cylinder driven by a keyframe plugin.
    Moving {
        /// Model name.
        model: String,
        /// Plugin name (file name without `.so`).
        plugin: String,
        /// Cylinder radius (m).
        radius: f64,
        /// Its trajectory.
        traj: Arc<KeyframeTrajectory>,
    },
    /// A cylinder (or sphere) that does not move.
    Static {
        /// Model name.
        model: String,
        /// Its footprint.
        circle: Circle,
    },
}

/// A parsed DynaBARN world file.
#[derive(Debug, Clone)]
pub struct WorldFile {
    /// Where it was read from.
    pub path: PathBuf,
    /// `N` from `world_N.world`, if the name has that form.
    pub index: Option<usize>,
    /// Obstacles in file order.
    pub obstacles: Vec<WorldObstacle>,
    /// Axis-aligned wall boxes.
    pub walls: Vec<Aabb>,
    /// Edges of rotated wall boxes.
    pub wall_segments: Vec<Segment>,
}

impl WorldFile {
    /// Difficulty bin from the world index.
    pub fn tier(&self) -> Tier {
        Tier::from_dynabarn_index(self.index)
    }

    /// Name for reports: the file stem.
    pub fn name(&self) -> String {
        self.path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    }
}

/// Parses a `.world` file, resolving each obstacle plugin in `lib`.
pub fn load_world(path: &Path, lib: &KeyframeLibrary) -> Result<WorldFile, LoadError> {
    let text = read_text(path)?;
    parse_world(path, &text, lib)
}

/// [`load_world`] on text already in memory (`path` names it in errors).
pub fn parse_world(path: &Path, text: &str, lib: &KeyframeLibrary) -> Result<WorldFile, LoadError> {
    let root = sdf::parse(text).map_err(|e| LoadError::at(path, e.line, e.message))?;
    if root.name != "sdf" {
        return Err(LoadError::at(
            path,
            root.line,
            format!("the root element is <{}>, not <sdf>", root.name),
        ));
    }
    let world = root
        .child("world")
        .ok_or_else(|| LoadError::new(path, "no <world> element (not a Gazebo world file?)"))?;
    let mut out = WorldFile {
        path: path.to_path_buf(),
        index: world_index(path),
        obstacles: Vec::new(),
        walls: Vec::new(),
        wall_segments: Vec::new(),
    };
    for inc in world.children_named("include") {
        let uri = inc.child("uri").map(|u| u.text.as_str()).unwrap_or("");
        if !matches!(uri, "model://ground_plane" | "model://sun") {
            return Err(LoadError::at(
                path,
                inc.line,
                format!(
                    "<include> of `{uri}` is not supported (only ground_plane and sun can be resolved)"
                ),
            ));
        }
    }
    if world.find("actor").is_some() {
        let line = world.find("actor").map_or(0, |a| a.line);
        return Err(LoadError::at(
            path,
            line,
            "Gazebo <actor> elements are not supported",
        ));
    }
    for model in world.children_named("model") {
        read_model(path, model, lib, &mut out)?;
    }
    if out.obstacles.is_empty() {
        return Err(LoadError::new(
            path,
            "the world has no obstacles (no cylinder models and no obstacle plugins)",
        ));
    }
    Ok(out)
}

/// The rows of a comma-separated table after its header line `header` (read by
/// [`lflh_core::table::rows`]; each with its line), blank lines skipped. An empty file, another
/// header and a row of another number of fields are errors naming the file and line.
pub(crate) fn table_rows(
    text: &str,
    path: &Path,
    header: &str,
    fields: usize,
) -> Result<Vec<lflh_core::table::Row>, LoadError> {
    let mut rows = lflh_core::table::rows(text);
    let syntax = |e: lflh_core::table::TableError| LoadError::at(path, e.line, e.message);
    match rows.next().transpose().map_err(syntax)? {
        Some(h) if h.joined() == header => {}
        Some(h) => {
            return Err(LoadError::at(
                path,
                h.line,
                format!("expected the header `{header}`, found `{}`", h.joined()),
            ));
        }
        None => return Err(LoadError::new(path, "the file is empty")),
    }
    let mut out = Vec::new();
    for row in rows {
        let row = row.map_err(syntax)?;
        if row.len() != fields {
            return Err(LoadError::at(
                path,
                row.line,
                format!(
                    "expected {fields} comma-separated fields, found {}",
                    row.len()
                ),
            ));
        }
        out.push(row);
    }
    Ok(out)
}

/// A number field of a table row (`what` names it in the error): finite and within
/// ±[`crate::sdf::MAX_COORDINATE`], as the world reader bounds coordinates.
pub(crate) fn csv_coordinate(
    field: &str,
    what: &str,
    path: &Path,
    line: usize,
) -> Result<f64, LoadError> {
    field
        .trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.abs() <= crate::sdf::MAX_COORDINATE)
        .ok_or_else(|| {
            LoadError::at(
                path,
                line,
                format!(
                    "{what} `{field}` is not a finite number within ±{}",
                    crate::sdf::MAX_COORDINATE
                ),
            )
        })
}

pub(crate) fn world_index(path: &Path) -> Option<usize> {
    let stem = path.file_stem()?.to_str()?;
    stem.strip_prefix("world_")?.parse().ok()
}

/// A planar pose from an SDF `<pose>` (x y z roll pitch yaw); roll and pitch must be zero
/// because the simulator is planar.
fn read_pose(path: &Path, parent: &Element) -> Result<Pose2, LoadError> {
    let Some(p) = parent.child("pose") else {
        return Ok(Pose2::default());
    };
    let v = sdf::numbers(p, 6).map_err(|e| LoadError::at(path, e.line, e.message))?;
    if v[3].abs() > 1e-9 || v[4].abs() > 1e-9 {
        return Err(LoadError::at(
            path,
            p.line,
            "non-zero roll or pitch cannot be represented in 2D",
        ));
    }
    Ok(Pose2::new(v[0], v[1], v[5]))
}

fn read_model(
    path: &Path,
    model: &Element,
    lib: &KeyframeLibrary,
    out: &mut WorldFile,
) -> Result<(), LoadError> {
    let name = model.attr("name").unwrap_or("").to_string();
    if name.is_empty() {
        return Err(LoadError::at(path, model.line, "a <model> has no name"));
    }
    let model_pose = read_pose(path, model)?;
    let plugins: Vec<&Element> = model.children_named("plugin").collect();
    if plugins.len() > 1 {
        return Err(LoadError::at(
            path,
            plugins[1].line,
            format!("model `{name}` has more than one plugin"),
        ));
    }
    let plugin = match plugins.first() {
        Some(p) => {
            let file = p.attr("filename").unwrap_or("");
            let stem = Path::new(file)
                .file_name()
                .and_then(|f| f.to_str())
                .unwrap_or("");
            let stem = stem.strip_suffix(".so").unwrap_or(stem);
            if stem.is_empty() {
                return Err(LoadError::at(
                    path,
                    p.line,
                    format!("the plugin of model `{name}` has no filename"),
                ));
            }
            let Some(t) = lib.get(stem) else {
                return Err(LoadError::at(
                    path,
                    p.line,
                    format!(
                        "model `{name}` uses the unknown plugin `{file}`: it is not in {}",
                        lib.path.display()
                    ),
                ));
            };
            Some((stem.to_string(), t.traj.clone()))
        }
        None => None,
    };
    let mut shapes = Vec::new();
    for link in model.children_named("link") {
        let link_pose = model_pose.compose(&read_pose(path, link)?);
        for col in link.children_named("collision") {
            let pose = link_pose.compose(&read_pose(path, col)?);
            let geom = col.child("geometry").ok_or_else(|| {
                LoadError::at(
                    path,
                    col.line,
                    format!("a collision of model `{name}` has no <geometry>"),
                )
            })?;
            shapes.push((pose, geom));
        }
    }
    if shapes.is_empty() {
        if plugin.is_some() {
            return Err(LoadError::at(
                path,
                model.line,
                format!("model `{name}` has a plugin but no collision geometry"),
            ));
        }
        // A purely visual model (a marker) has nothing to collide with.
        return Ok(());
    }
    for (pose, geom) in shapes {
        let radius_of = |e: &Element| -> Result<f64, LoadError> {
            let r = e.child("radius").ok_or_else(|| {
                LoadError::at(path, e.line, format!("<{}> without <radius>", e.name))
            })?;
            let v = sdf::numbers(r, 1).map_err(|er| LoadError::at(path, er.line, er.message))?;
            if v[0] <= 0.0 {
                return Err(LoadError::at(path, r.line, "radius must be positive"));
            }
            Ok(v[0])
        };
        if let Some(c) = geom.child("cylinder").or_else(|| geom.child("sphere")) {
            let radius = radius_of(c)?;
            match &plugin {
                Some((pl, traj)) => out.obstacles.push(WorldObstacle::Moving {
                    model: name.clone(),
                    plugin: pl.clone(),
                    radius,
                    traj: traj.clone(),
                }),
                None => out.obstacles.push(WorldObstacle::Static {
                    model: name.clone(),
                    circle: Circle::new(pose.position(), radius),
                }),
            }
        } else if let Some(b) = geom.child("box") {
            if plugin.is_some() {
                return Err(LoadError::at(
                    path,
                    b.line,
                    format!("model `{name}`: moving boxes are not supported"),
                ));
            }
            let size = b
                .child("size")
                .ok_or_else(|| LoadError::at(path, b.line, "<box> without <size>"))?;
            let s = sdf::numbers(size, 3).map_err(|e| LoadError::at(path, e.line, e.message))?;
            add_box(out, pose, Vec2::new(s[0], s[1]));
        } else {
            let kind = geom.children.first().map_or("nothing", |c| c.name.as_str());
            return Err(LoadError::at(
                path,
                geom.line,
                format!("model `{name}`: unsupported geometry <{kind}>"),
            ));
        }
    }
    Ok(())
}

fn add_box(out: &mut WorldFile, pose: Pose2, size: Vec2) {
    let quarter = (pose.yaw / std::f64::consts::FRAC_PI_2).round();
    let aligned = (pose.yaw - quarter * std::f64::consts::FRAC_PI_2).abs() < 1e-9;
    if aligned {
        let s = if (quarter as i64).rem_euclid(2) == 1 {
            Vec2::new(size.y, size.x)
        } else {
            size
        };
        out.walls.push(Aabb::from_center_size(pose.position(), s));
    } else {
        let h = size * 0.5;
        let c = [
            Vec2::new(-h.x, -h.y),
            Vec2::new(h.x, -h.y),
            Vec2::new(h.x, h.y),
            Vec2::new(-h.x, h.y),
        ]
        .map(|p| pose.transform_point(p));
        for i in 0..4 {
            out.wall_segments.push(Segment::new(c[i], c[(i + 1) % 4]));
        }
    }
}

/// The DynaBARN task and how trials vary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DynaBarnTask {
    /// Start pose (outside the open side, facing −x).
    pub start: Pose2,
    /// Goal.
    pub goal: Vec2,
    /// Success radius (m).
    pub goal_radius: f64,
    /// Timeout (s).
    pub time_limit: f64,
    /// Range of the world-clock offset T₀ drawn per trial (s): obstacles start at animation
    /// time T₀. The official harness lets roughly 5–20 s of simulation pass before the
    /// robot starts.
    pub phase_offset: [f64; 2],
}

impl Default for DynaBarnTask {
    fn default() -> Self {
        DynaBarnTask {
            start: Pose2::new(11.0, 0.0, std::f64::consts::PI),
            goal: Vec2::new(-9.0, 0.0),
            goal_radius: 1.0,
            time_limit: 100.0,
            phase_offset: [5.0, 20.0],
        }
    }
}

impl WorldFile {
    /// The global path of the task on this world's static map (walls and static discs).
    pub fn global_path(
        &self,
        task: &DynaBarnTask,
        cfg: &GlobalPlannerConfig,
    ) -> Result<Vec<Vec2>, LoadError> {
        let discs: Vec<Circle> = self
            .obstacles
            .iter()
            .filter_map(|o| match o {
                WorldObstacle::Static { circle, .. } => Some(*circle),
                WorldObstacle::Moving { .. } => None,
            })
            .collect();
        static_global_path(
            &self.walls,
            &self.wall_segments,
            &discs,
            task.start.position(),
            task.goal,
            cfg,
        )
        .map_err(|e| LoadError::new(&self.path, e.to_string()))
    }

    /// A world instance for one trial, with the obstacle clock offset drawn from `rng` and
    /// the given global path (see [`WorldFile::global_path`]). Returns the world and the
    /// offset used.
    pub fn instantiate(
        &self,
        task: &DynaBarnTask,
        global_path: &[Vec2],
        rng: &mut impl rand::Rng,
    ) -> (World, f64) {
        let [lo, hi] = task.phase_offset;
        let t0 = if hi > lo {
            rng.random_range(lo..hi)
        } else {
            lo
        };
        let scripted = self
            .obstacles
            .iter()
            .map(|o| match o {
                WorldObstacle::Moving { radius, traj, .. } => ScriptedDisc {
                    radius: *radius,
                    motion: Motion::Keyframes {
                        traj: traj.clone(),
                        t0,
                    },
                },
                WorldObstacle::Static { circle, .. } => ScriptedDisc {
                    radius: circle.radius,
                    motion: Motion::Static(circle.center),
                },
            })
            .collect();
        let world = World {
            name: self.name(),
            walls: self.walls.clone(),
            wall_segments: self.wall_segments.clone(),
            field: ObstacleField::new(scripted, None),
            task: Task {
                start: task.start,
                goal: task.goal,
                goal_radius: task.goal_radius,
                time_limit: task.time_limit,
                global_path: global_path.to_vec(),
                clock_start_distance: 0.0,
                mapping: None,
            },
        };
        (world, t0)
    }
}

/// The `.world` files named by `p`: the file itself, or every `*.world` in the directory,
/// ordered by world index (then name).
pub fn world_files(p: &Path) -> Result<Vec<PathBuf>, LoadError> {
    let meta = std::fs::metadata(p).map_err(|e| LoadError::new(p, format!("cannot open: {e}")))?;
    if meta.is_file() {
        return Ok(vec![p.to_path_buf()]);
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(p)
        .map_err(|e| LoadError::new(p, format!("cannot list: {e}")))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|f| f.extension().is_some_and(|x| x == "world"))
        .collect();
    files.sort_by_key(|f| (world_index(f).unwrap_or(usize::MAX), f.clone()));
    if files.is_empty() {
        return Err(LoadError::new(p, "no .world files in this directory"));
    }
    Ok(files)
}
