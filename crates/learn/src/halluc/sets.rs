//! The obstacle-set file: what `hallucinate sample` writes and the planner's data set reads.
//!
//! One CSV row per obstacle; [`sets_csv`] documents the columns. The reader refuses anything it
//! could misread (a wrong header, a non-finite number, sets out of order), naming the file and
//! the line, because the sets' order seeds their renders: a shuffled file would silently be
//! another data set.

use crate::decoder::{Obstacle, Shape};
use crate::halluc::sample::ObstacleSet;
use std::fmt::Write as _;
use std::path::Path;

/// Why an obstacle-set file was refused: the file, the line and the problem.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct SetsError(pub String);

/// The header of the obstacle-set CSV.
pub const SETS_HEADER: &str = "window,t,sample,obstacle,x0,y0,vx,vy,a,b,goal_x,goal_y,label";

/// The header of obstacle-set files written before sets carried a goal (still read).
pub const SETS_HEADER_V1: &str = "window,t,sample,obstacle,x0,y0,vx,vy,a,b";

/// Obstacle sets as CSV: one row per obstacle; `window` is the index of the window's t = 0
/// sample in the recording and `t` its time; positions are in the body frame at t = 0 and
/// the centre at time τ after it is (x0 + vx·τ, y0 + vy·τ); a, b are the semi-axes (both the
/// radius for circles); goal_x, goal_y are the set's own local goal (a unit vector in the
/// same frame, repeated on each of its rows), empty where the data set's goal mode decides;
/// `label` the recording sample whose command labels the set, empty for the window's own.
pub fn sets_csv(sets: &[ObstacleSet], times: &[f64]) -> String {
    let mut s = String::from(SETS_HEADER);
    s.push('\n');
    for set in sets {
        for (i, o) in set.obstacles.iter().enumerate() {
            let (a, b) = match o.shape {
                Shape::Circle(r) => (r, r),
                Shape::Ellipse([a, b]) => (a, b),
            };
            let goal = set
                .goal
                .map(|g| format!("{:.6},{:.6}", g[0], g[1]))
                .unwrap_or_else(|| ",".into());
            let label = set.label.map(|l| l.to_string()).unwrap_or_default();
            let _ = writeln!(
                s,
                "{},{:.2},{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{goal},{label}",
                set.window,
                times.get(set.window).copied().unwrap_or(f64::NAN),
                set.sample,
                i,
                o.p0[0],
                o.p0[1],
                o.v[0],
                o.v[1],
                a,
                b
            );
        }
    }
    s
}

/// Reads obstacle sets written by [`sets_csv`]; errors name the file and line.
pub fn parse_sets_csv(text: &str, path: &Path) -> Result<Vec<ObstacleSet>, SetsError> {
    let syntax = |e: lflh_core::table::TableError| {
        SetsError(format!("{} line {}: {}", path.display(), e.line, e.message))
    };
    let mut rows = lflh_core::table::rows(text);
    let fields = match rows.next().transpose().map_err(syntax)? {
        Some(h) if h.joined() == SETS_HEADER => 13,
        Some(h) if h.joined() == SETS_HEADER_V1 => 10,
        _ => {
            return Err(SetsError(format!(
                "{}: not an obstacle-set file (the first line must be `{SETS_HEADER}`)",
                path.display()
            )));
        }
    };
    let mut sets: Vec<ObstacleSet> = Vec::new();
    for row in rows {
        let f = row.map_err(syntax)?;
        let bad = |what: &str| {
            SetsError(format!(
                "{} line {}: {what}: `{}`",
                path.display(),
                f.line,
                f.joined()
            ))
        };
        if f.len() != fields {
            return Err(bad(&format!("expected {fields} fields")));
        }
        let int = |i: usize| f.get(i).parse::<usize>().map_err(|_| bad("not an integer"));
        let num = |i: usize| {
            f.get(i)
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad("not a finite number"))
        };
        let (window, sample, obstacle) = (int(0)?, int(2)?, int(3)?);
        let (a, b) = (num(8)?, num(9)?);
        if !(a > 0.0 && b > 0.0) {
            return Err(bad("sizes must be positive"));
        }
        let goal = if fields == 13 && !(f.get(10).is_empty() && f.get(11).is_empty()) {
            let g = [num(10)?, num(11)?];
            let n = g[0].hypot(g[1]);
            if !(0.5..=1.5).contains(&n) {
                return Err(bad("the goal must be a unit vector"));
            }
            Some([g[0] / n, g[1] / n])
        } else {
            None
        };
        let label = if fields == 13 && !f.get(12).is_empty() {
            Some(int(12)?)
        } else {
            None
        };
        let o = Obstacle {
            p0: [num(4)?, num(5)?],
            v: [num(6)?, num(7)?],
            shape: if a == b {
                Shape::Circle(a)
            } else {
                Shape::Ellipse([a, b])
            },
        };
        match sets.last_mut() {
            Some(s) if s.window == window && s.sample == sample => {
                if s.goal != goal || s.label != label {
                    return Err(bad("the rows of a set must share its goal and label"));
                }
                if obstacle != s.obstacles.len() {
                    return Err(bad("obstacles of a set must be numbered 0, 1, … in order"));
                }
                s.obstacles.push(o);
            }
            last => {
                if obstacle != 0 {
                    return Err(bad("a set must start with obstacle 0"));
                }
                // The sets' order is their data points' order, which seeds their renders: a
                // shuffled or repeated file would silently be another data set.
                if let Some(p) = last
                    && (window, sample) <= (p.window, p.sample)
                {
                    return Err(bad(&format!(
                        "sets must come in increasing (window, sample) order, as `hallucinate sample` writes them (this one follows window {} sample {}: a shuffled or repeated set)",
                        p.window, p.sample
                    )));
                }
                sets.push(ObstacleSet {
                    window,
                    sample,
                    obstacles: vec![o],
                    goal,
                    label,
                });
            }
        }
    }
    Ok(sets)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(window: usize, sample: usize, n: usize, goal: Option<[f64; 2]>) -> ObstacleSet {
        ObstacleSet {
            window,
            sample,
            obstacles: (0..n)
                .map(|i| Obstacle {
                    p0: [1.5 + i as f64, -0.25],
                    v: [0.5, -1.0],
                    shape: if i % 2 == 0 {
                        Shape::Circle(0.375)
                    } else {
                        Shape::Ellipse([0.5, 0.25])
                    },
                })
                .collect(),
            goal,
            label: (sample == 1).then_some(40),
        }
    }

    #[test]
    fn sets_read_back_as_written_and_bad_rows_name_their_line() {
        let sets = vec![
            set(3, 0, 2, None),
            set(3, 1, 1, Some([0.6, 0.8])),
            set(9, 0, 3, None),
        ];
        let times: Vec<f64> = (0..10).map(|k| k as f64 * 0.02).collect();
        let text = sets_csv(&sets, &times);
        let p = Path::new("s.csv");
        assert_eq!(parse_sets_csv(&text, p).unwrap(), sets);
        // A Windows line end and a blank line change nothing.
        let crlf = text.replace('\n', "\r\n") + "\r\n";
        assert_eq!(parse_sets_csv(&crlf, p).unwrap(), sets);
        let err = |t: &str| parse_sets_csv(t, p).unwrap_err().0;
        assert!(err("a,b\n").contains("not an obstacle-set file"));
        let mut lines: Vec<String> = text.lines().map(String::from).collect();
        lines[3] = lines[3].replacen("0.500000", "NaN", 1);
        let e = err(&lines.join("\n"));
        assert!(e.starts_with("s.csv line 4: not a finite number"), "{e}");
        let short = text.replacen(",40\n", "\n", 1);
        let e = err(&short);
        assert!(e.starts_with("s.csv line 4: expected 13 fields"), "{e}");
        // Sets out of order: the last set moved first.
        let mut rows: Vec<&str> = text.lines().collect();
        let last: Vec<&str> = rows.split_off(4);
        let shuffled = [&rows[..1], &last[..], &rows[1..]].concat().join("\n");
        let e = err(&shuffled);
        assert!(e.contains("line 5: sets must come in increasing"), "{e}");
    }
}
