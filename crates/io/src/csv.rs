//! The canonical recording file: CSV with a header, one sample per line.
//!
//! ```text
//! t,x,y,yaw,v,omega,cmd_v,cmd_omega
//! 0,0,0,0,0,0,0.7021,0.3310
//! 0.02,0.0001,0,0,0.2,0.25,0.7021,0.3310
//! ```
//!
//! | column | meaning |
//! |---|---|
//! | `t` | time since the start of the recording (s); 0.02 s steps, a larger step is a gap |
//! | `x`, `y`, `yaw` | pose in the odometry (world) frame (m, m, rad) |
//! | `v`, `omega` | measured body-frame forward speed (m/s) and yaw rate (rad/s) |
//! | `cmd_v`, `cmd_omega` | the velocity command being followed (m/s, rad/s) |
//!
//! Numbers are written in Rust's shortest round-trip form, so reading a file back gives the
//! very same values. Any tool that reads CSV reads it.

use crate::atomic::write_atomic;
use crate::error::{Error, Result};
use lflh_core::recording::{Recording, RecordingError, Sample};
use lflh_core::{Pose2, Twist};
use std::fmt::Write as _;
use std::path::Path;

/// The header line of a recording file.
pub const HEADER: &str = "t,x,y,yaw,v,omega,cmd_v,cmd_omega";

const COLUMNS: [&str; 8] = ["t", "x", "y", "yaw", "v", "omega", "cmd_v", "cmd_omega"];

/// The recording as CSV text.
pub fn to_csv(rec: &Recording) -> String {
    let mut s = String::with_capacity(120 * (rec.len() + 1));
    s.push_str(HEADER);
    s.push('\n');
    for x in rec.samples() {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{}",
            x.t, x.pose.x, x.pose.y, x.pose.yaw, x.vel.v, x.vel.omega, x.cmd.v, x.cmd.omega
        );
    }
    s
}

/// Writes a recording file atomically.
pub fn write_recording(path: &Path, rec: &Recording) -> Result<()> {
    write_atomic(path, to_csv(rec).as_bytes())
}

/// Reads a recording file and checks it is a valid 50 Hz recording (see
/// [`Recording::new`]). Errors name the file and line.
pub fn read_recording(path: &Path) -> Result<Recording> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_recording(&text, path)
}

/// Parses recording text (`path` only names it in errors).
pub fn parse_recording(text: &str, path: &Path) -> Result<Recording> {
    let samples = parse_samples(text, path)?;
    Recording::new(samples).map_err(|e| {
        let (index, msg) = match &e {
            RecordingError::NonFinite { index, .. }
            | RecordingError::NonMonotonic { index, .. }
            | RecordingError::OffGrid { index, .. }
            | RecordingError::OutOfRange { index, .. } => (*index, e.to_string()),
        };
        // Sample k is on line k + 2 (after the header); the message's own "sample k" prefix
        // is replaced by the line.
        let msg = msg
            .split_once(": ")
            .map_or(msg.clone(), |(_, m)| m.to_string());
        let hint = if matches!(e, RecordingError::OffGrid { .. }) {
            "; `dyna-lflh data import` resamples a file to 50 Hz"
        } else {
            ""
        };
        Error::line(path, index + 2, format!("{msg}{hint}"))
    })
}

/// Reads the samples of a file in the canonical layout without requiring the 50 Hz grid
/// (for import, which resamples): header, column count, numbers, finiteness and increasing
/// time are checked.
pub fn read_samples(path: &Path) -> Result<Vec<Sample>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_samples(&text, path)
}

/// Parses sample lines (`path` only names it in errors).
pub fn parse_samples(text: &str, path: &Path) -> Result<Vec<Sample>> {
    let syntax = |e: lflh_core::table::TableError| Error::line(path, e.line, e.message);
    let mut rows = lflh_core::table::rows(text);
    match rows.next().transpose().map_err(syntax)? {
        None => {
            return Err(Error::invalid(
                path,
                format!("the file is empty; a recording starts with the header `{HEADER}`"),
            ));
        }
        Some(h) => {
            if h.line != 1 || h.joined() != HEADER {
                return Err(Error::line(
                    path,
                    1,
                    format!(
                        "the header must be `{HEADER}`, found `{}`",
                        text.lines()
                            .next()
                            .unwrap_or("")
                            .trim_start_matches('\u{feff}')
                    ),
                ));
            }
        }
    }
    let mut out: Vec<Sample> = Vec::new();
    let mut last_line = 1;
    for row in rows {
        let fields = row.map_err(syntax)?;
        let lineno = fields.line;
        // Sample k must be on line k + 2: a gap is an empty line inside the data (empty
        // lines after the last sample are fine).
        if lineno != last_line + 1 {
            return Err(Error::line(
                path,
                last_line + 1,
                "empty line inside the data",
            ));
        }
        last_line = lineno;
        if fields.len() != COLUMNS.len() {
            return Err(Error::line(
                path,
                lineno,
                format!(
                    "expected {} columns ({HEADER}), found {}",
                    COLUMNS.len(),
                    fields.len()
                ),
            ));
        }
        let mut v = [0.0f64; 8];
        for (k, f) in fields.fields().enumerate() {
            let x: f64 = f.parse().map_err(|_| {
                Error::line(
                    path,
                    lineno,
                    format!("column `{}`: `{f}` is not a number", COLUMNS[k]),
                )
            })?;
            if !x.is_finite() {
                return Err(Error::line(
                    path,
                    lineno,
                    format!("column `{}` is {f}", COLUMNS[k]),
                ));
            }
            v[k] = x;
        }
        let s = Sample {
            t: v[0],
            pose: Pose2::new(v[1], v[2], v[3]),
            vel: Twist::new(v[4], v[5]),
            cmd: Twist::new(v[6], v[7]),
        };
        if let Some(prev) = out.last()
            && s.t <= prev.t
        {
            return Err(Error::line(
                path,
                lineno,
                format!(
                    "t = {} s is not after the previous sample's t = {} s",
                    s.t, prev.t
                ),
            ));
        }
        out.push(s);
    }
    if out.is_empty() {
        return Err(Error::invalid(path, "the file has a header but no samples"));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use lflh_core::explore::{ExploreConfig, explore};
    use lflh_core::robot::RobotConfig;

    fn p() -> &'static Path {
        Path::new("rec.csv")
    }

    #[test]
    fn round_trip_is_exact() {
        let rec = explore(
            &ExploreConfig::default(),
            &RobotConfig::default(),
            20.0,
            1,
            &mut |_| {},
        )
        .unwrap();
        let text = to_csv(&rec);
        assert!(text.starts_with("t,x,y,yaw,v,omega,cmd_v,cmd_omega\n0,"));
        assert_eq!(parse_recording(&text, p()).unwrap(), rec);
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("r.csv");
        write_recording(&f, &rec).unwrap();
        assert_eq!(read_recording(&f).unwrap(), rec);
    }

    fn err(text: &str) -> String {
        parse_recording(text, p()).unwrap_err().to_string()
    }

    #[test]
    fn bad_files_name_the_line_and_problem() {
        let h = format!("{HEADER}\n");
        assert_eq!(
            err("t,x,y\n0,0,0\n"),
            format!("rec.csv:1: the header must be `{HEADER}`, found `t,x,y`")
        );
        assert!(err("").contains("rec.csv: the file is empty"));
        assert!(err(&h).contains("no samples"));
        let e = err(&format!("{h}0,0,0,0,0,0,0,0\n0.02,0,0,0,0,0,0\n"));
        assert_eq!(
            e,
            format!("rec.csv:3: expected 8 columns ({HEADER}), found 7")
        );
        let e = err(&format!("{h}0,0,0,0,0,0,0,0\n0.02,0,NaN,0,0,0,0,0\n"));
        assert_eq!(e, "rec.csv:3: column `y` is NaN");
        let e = err(&format!("{h}0,0,0,0,0,0,0,0\n0.02,0,0,abc,0,0,0,0\n"));
        assert_eq!(e, "rec.csv:3: column `yaw`: `abc` is not a number");
        let e = err(&format!(
            "{h}0,0,0,0,0,0,0,0\n0.02,0,0,0,0,0,0,0\n0.02,0,0,0,0,0,0,0\n"
        ));
        assert_eq!(
            e,
            "rec.csv:4: t = 0.02 s is not after the previous sample's t = 0.02 s"
        );
        let e = err(&format!("{h}0,0,0,0,0,0,0,0\n0.01,0,0,0,0,0,0,0\n"));
        assert!(
            e.starts_with("rec.csv:3: step of 0.01 s from t = 0 s is not on the 50 Hz grid"),
            "{e}"
        );
        assert!(e.contains("data import"), "{e}");
        let e = err(&format!("{h}0,0,0,0,0,0,0,0\n\n0.02,0,0,0,0,0,0,0\n"));
        assert_eq!(e, "rec.csv:3: empty line inside the data");
        // Windows line ends and a trailing blank line are fine; a gap is a recording with two
        // segments, not an error.
        let r = parse_recording(
            &format!("{h}0,0,0,0,0,0,0,0\r\n0.02,0,0,0,0,0,0,0\r\n1,0,0,0,0,0,0,0\n\n"),
            p(),
        )
        .unwrap();
        assert_eq!(r.segments().len(), 2);
        let e = read_recording(Path::new("/nonexistent/r.csv"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("/nonexistent/r.csv: "), "{e}");
    }
}
