//! The DynaBARN data shipped inside the program: both world sets and the obstacle keyframes,
//! in the project's own compact format, so that a bare clone (or an installed binary) runs
//! DynaBARN with no outside files.
//!
//! The files live in `data/dynabarn/` at the repository root (with the MIT licence of the
//! BARN Challenge repositories, the provenance and the citation) and are compiled in:
//!
//! - `worlds.csv`: one row per obstacle or wall of every world, `set,world,kind,model,plugin,
//!   x0,y0,x1,y1,radius`, where `kind` is `moving` (a cylinder on a keyframe plugin: model,
//!   plugin, radius), `static` (a cylinder that does not move: model, centre `x0,y0`, radius),
//!   `wall` (an axis-aligned box: corners `x0,y0` and `x1,y1`) or `segment` (an edge of a
//!   rotated box). Within a world, the rows keep the order [`load_world`] gives.
//! - `keyframes.csv`: the keyframe table in the format of [`KeyframeLibrary::parse`].
//!
//! `dyna-lflh data bundle-dynabarn` writes both from the Gazebo world files and the keyframe
//! table ([`worlds_csv`], [`keyframes_csv`]); a test checks that the shipped files are what
//! that command writes and that every world reads back equal to its Gazebo file. Numbers are
//! written as the shortest decimal that reads back to the same double, so nothing is rounded.

use crate::dynabarn::{KeyframeLibrary, WorldFile, WorldObstacle, load_world, world_files};
use crate::error::LoadError;
use lflh_core::{Aabb, Circle, Segment, Vec2};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The shipped world table.
pub const WORLDS_CSV: &str = include_str!("../../../data/dynabarn/worlds.csv");
/// The shipped keyframe table.
pub const KEYFRAMES_CSV: &str = include_str!("../../../data/dynabarn/keyframes.csv");
/// Header of the world table.
pub const WORLDS_HEADER: &str = "set,world,kind,model,plugin,x0,y0,x1,y1,radius";

/// One of the two DynaBARN world sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum WorldSet {
    /// Set A, `DynaBARN_worlds_60`: the 60 worlds of the DynaBARN paper (and of Dyna-LfLH's).
    A,
    /// Set B, `all_cylinder_worlds`: 60 denser worlds on the same plugins (the BARN
    /// Challenge harness's world indexes 300–359).
    B,
}

impl WorldSet {
    /// Both sets.
    pub const ALL: [WorldSet; 2] = [WorldSet::A, WorldSet::B];

    /// The set's letter in the world table.
    pub fn letter(self) -> &'static str {
        match self {
            WorldSet::A => "A",
            WorldSet::B => "B",
        }
    }

    /// The name of the set's directory of Gazebo files in the DynaBARN distribution.
    pub fn dir_name(self) -> &'static str {
        match self {
            WorldSet::A => "DynaBARN_worlds_60",
            WorldSet::B => "all_cylinder_worlds",
        }
    }

    fn from_letter(s: &str) -> Option<WorldSet> {
        match s {
            "A" => Some(WorldSet::A),
            "B" => Some(WorldSet::B),
            _ => None,
        }
    }
}

/// The name errors about the shipped keyframes give.
pub fn keyframes_path() -> PathBuf {
    PathBuf::from("data/dynabarn/keyframes.csv")
}

/// The name errors about the shipped world table give.
pub fn worlds_path() -> PathBuf {
    PathBuf::from("data/dynabarn/worlds.csv")
}

/// The shipped keyframe library.
pub fn keyframes() -> Result<KeyframeLibrary, LoadError> {
    KeyframeLibrary::parse(KEYFRAMES_CSV, &keyframes_path())
}

/// The shipped worlds of `set`, their obstacles resolved in `lib`.
pub fn worlds(set: WorldSet, lib: &KeyframeLibrary) -> Result<Vec<WorldFile>, LoadError> {
    Ok(parse_worlds(WORLDS_CSV, &worlds_path(), lib)?
        .into_iter()
        .filter(|(s, _)| *s == set)
        .map(|(_, w)| w)
        .collect())
}

/// World `index` of the shipped `set`, with the shipped keyframes.
pub fn world(set: WorldSet, index: usize) -> Result<WorldFile, LoadError> {
    worlds(set, &keyframes()?)?
        .into_iter()
        .find(|w| w.index == Some(index))
        .ok_or_else(|| {
            LoadError::new(
                &worlds_path(),
                format!("set {} has no world {index}", set.letter()),
            )
        })
}

/// The path a world read from the table carries: `<set dir>/world_N.world`, so that its
/// name and tier are those of the Gazebo file it came from.
fn world_path(set: WorldSet, index: usize) -> PathBuf {
    Path::new(set.dir_name()).join(format!("world_{index}.world"))
}

/// Reads a world table (`path` names it in errors): every world of every set in it, in
/// table order, with each moving obstacle's plugin resolved in `lib`.
pub fn parse_worlds(
    text: &str,
    path: &Path,
    lib: &KeyframeLibrary,
) -> Result<Vec<(WorldSet, WorldFile)>, LoadError> {
    let rows = crate::dynabarn::table_rows(text, path, WORLDS_HEADER, 10)?;
    let mut out: Vec<(WorldSet, WorldFile)> = Vec::new();
    // The line each world's rows began on, to report a world split in two runs.
    let mut seen = std::collections::HashMap::new();
    for f in rows {
        let ln = f.line;
        let set = WorldSet::from_letter(f.get(0))
            .ok_or_else(|| LoadError::at(path, ln, format!("unknown world set `{}`", f.get(0))))?;
        let index: usize = f
            .get(1)
            .parse()
            .ok()
            .filter(|&i| i < 1_000_000)
            .ok_or_else(|| LoadError::at(path, ln, format!("bad world index `{}`", f.get(1))))?;
        let num = |i: usize, what: &str| crate::dynabarn::csv_coordinate(f.get(i), what, path, ln);
        let new_world = out
            .last()
            .is_none_or(|(s, w)| *s != set || w.index != Some(index));
        if new_world {
            if let Some(first) = seen.insert((set, index), ln) {
                return Err(LoadError::at(
                    path,
                    ln,
                    format!(
                        "world {}/{index} continues here after other worlds (it began on line {first})",
                        set.letter()
                    ),
                ));
            }
            out.push((
                set,
                WorldFile {
                    path: world_path(set, index),
                    index: Some(index),
                    obstacles: Vec::new(),
                    walls: Vec::new(),
                    wall_segments: Vec::new(),
                },
            ));
        }
        let w = &mut out.last_mut().expect("a world was pushed").1;
        match f.get(2) {
            "moving" => {
                let radius = num(9, "radius")?;
                if radius <= 0.0 {
                    return Err(LoadError::at(path, ln, "radius must be positive"));
                }
                let t = lib.get(f.get(4)).ok_or_else(|| {
                    LoadError::at(
                        path,
                        ln,
                        format!(
                            "unknown plugin `{}`: it is not in {}",
                            f.get(4),
                            lib.path.display()
                        ),
                    )
                })?;
                w.obstacles.push(WorldObstacle::Moving {
                    model: f.get(3).to_string(),
                    plugin: f.get(4).to_string(),
                    radius,
                    traj: t.traj.clone(),
                });
            }
            "static" => {
                let radius = num(9, "radius")?;
                if radius <= 0.0 {
                    return Err(LoadError::at(path, ln, "radius must be positive"));
                }
                w.obstacles.push(WorldObstacle::Static {
                    model: f.get(3).to_string(),
                    circle: Circle::new(Vec2::new(num(5, "x0")?, num(6, "y0")?), radius),
                });
            }
            "wall" => {
                let (min, max) = (
                    Vec2::new(num(5, "x0")?, num(6, "y0")?),
                    Vec2::new(num(7, "x1")?, num(8, "y1")?),
                );
                if !(min.x <= max.x && min.y <= max.y) {
                    return Err(LoadError::at(
                        path,
                        ln,
                        "a wall's first corner must be its lower left",
                    ));
                }
                w.walls.push(Aabb { min, max });
            }
            "segment" => w.wall_segments.push(Segment::new(
                Vec2::new(num(5, "x0")?, num(6, "y0")?),
                Vec2::new(num(7, "x1")?, num(8, "y1")?),
            )),
            other => {
                return Err(LoadError::at(
                    path,
                    ln,
                    format!("unknown kind `{other}` (moving, static, wall or segment)"),
                ));
            }
        }
    }
    if out.is_empty() {
        return Err(LoadError::new(path, "no world rows"));
    }
    if let Some((s, w)) = out.iter().find(|(_, w)| w.obstacles.is_empty()) {
        return Err(LoadError::new(
            path,
            format!(
                "world {}/{} has no obstacles",
                s.letter(),
                w.index.unwrap_or(0)
            ),
        ));
    }
    Ok(out)
}

/// Writes the world table of `sets` (each set's worlds in the order given); refuses a world
/// whose file is not named `world_N.world` or whose model names hold a comma.
pub fn worlds_csv(sets: &[(WorldSet, &[WorldFile])]) -> Result<String, LoadError> {
    let mut s = String::new();
    s.push_str(WORLDS_HEADER);
    s.push('\n');
    for (set, worlds) in sets {
        let l = set.letter();
        for w in worlds.iter() {
            let n = w
                .index
                .ok_or_else(|| LoadError::new(&w.path, "not named world_N.world"))?;
            for o in &w.obstacles {
                // (kind, model, plugin, centre, radius)
                let (kind, model, plugin, xy, r) = match o {
                    WorldObstacle::Moving {
                        model,
                        plugin,
                        radius,
                        ..
                    } => ("moving", model, plugin.as_str(), ",".to_string(), *radius),
                    WorldObstacle::Static { model, circle } => (
                        "static",
                        model,
                        "",
                        format!("{:?},{:?}", circle.center.x, circle.center.y),
                        circle.radius,
                    ),
                };
                if model.contains(',') || plugin.contains(',') {
                    return Err(LoadError::new(
                        &w.path,
                        format!("the model or plugin name `{model}` / `{plugin}` holds a comma"),
                    ));
                }
                writeln!(s, "{l},{n},{kind},{model},{plugin},{xy},,,{r:?}").expect("string");
            }
            for b in &w.walls {
                writeln!(
                    s,
                    "{l},{n},wall,,,{:?},{:?},{:?},{:?},",
                    b.min.x, b.min.y, b.max.x, b.max.y
                )
                .expect("string");
            }
            for g in &w.wall_segments {
                writeln!(
                    s,
                    "{l},{n},segment,,,{:?},{:?},{:?},{:?},",
                    g.a.x, g.a.y, g.b.x, g.b.y
                )
                .expect("string");
            }
        }
    }
    Ok(s)
}

/// Writes `lib` as a keyframe table: plugins by difficulty (easy, medium, hard, then any
/// other, by name), then by number, keyframes in order.
pub fn keyframes_csv(lib: &KeyframeLibrary) -> String {
    let mut names: Vec<(&str, &crate::dynabarn::PluginTrajectory)> = lib.plugins().collect();
    let rank = |d: &str| match d {
        "easy" => 0,
        "medium" => 1,
        "hard" => 2,
        _ => 3,
    };
    let number = |n: &str| -> u64 {
        let digits: String = n.chars().rev().take_while(|c| c.is_ascii_digit()).collect();
        digits
            .chars()
            .rev()
            .collect::<String>()
            .parse()
            .unwrap_or(0)
    };
    names.sort_by(|a, b| {
        (rank(&a.1.difficulty), &a.1.difficulty, number(a.0), a.0).cmp(&(
            rank(&b.1.difficulty),
            &b.1.difficulty,
            number(b.0),
            b.0,
        ))
    });
    let mut s = String::from("plugin,difficulty,period_s,k,t_s,x_m,y_m\n");
    for (name, p) in names {
        let period = p.traj.period();
        for (k, (t, q)) in p.traj.times().iter().zip(p.traj.points()).enumerate() {
            writeln!(
                s,
                "{name},{},{period:?},{k},{t:?},{:?},{:?}",
                p.difficulty, q.x, q.y
            )
            .expect("string");
        }
    }
    s
}

/// Both tables from a DynaBARN distribution directory (`dir` holds `obstacle_keyframes.csv`,
/// `DynaBARN_worlds_60/` and `all_cylinder_worlds/`): `(worlds.csv, keyframes.csv)`.
pub fn bundle_from(dir: &Path) -> Result<(String, String), LoadError> {
    let kf = dir.join("obstacle_keyframes.csv");
    let lib = KeyframeLibrary::load(&kf)?;
    let mut sets = Vec::new();
    for set in WorldSet::ALL {
        let files = world_files(&dir.join(set.dir_name()))?;
        let worlds = files
            .iter()
            .map(|f| load_world(f, &lib))
            .collect::<Result<Vec<_>, _>>()?;
        sets.push((set, worlds));
    }
    let refs: Vec<(WorldSet, &[WorldFile])> = sets.iter().map(|(s, w)| (*s, &w[..])).collect();
    let worlds = worlds_csv(&refs)?;
    Ok((worlds, keyframes_csv(&lib)))
}
