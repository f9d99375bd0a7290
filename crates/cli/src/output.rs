//! Writing results: atomic file writes, `episodes.csv`, and the summary table.

use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};
use lflh_sim::{Rates, Summary};
use std::fmt::Write as _;
use std::path::Path;

/// Writes `bytes` to `path` atomically (see [`lflh_io::write_atomic`]): a crash leaves either
/// the old file or the new one, never a half-written file under the final name.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(lflh_io::write_atomic(path, bytes)?)
}

/// A progress bar of `len` steps drawn with `template` (indicatif's syntax), the project's
/// one look (`=> ` bars); hidden with `--quiet`.
pub fn progress_bar(quiet: bool, len: u64, template: &str) -> ProgressBar {
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(len)
    };
    bar.set_style(
        ProgressStyle::with_template(template)
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar
}

fn rate_line(label: &str, r: &Rates) -> String {
    let time = match (r.time_success_mean, r.time_success_sd) {
        (Some(m), Some(sd)) => format!("{m:6.1} ± {sd:4.1}"),
        (Some(m), None) => format!("{m:6.1}"),
        _ => "     -".to_string(),
    };
    format!(
        "{label:<8} {:>8} {:>8.3} {:>9.3} {:>8.3}   [{:.3}, {:.3}]   {time}",
        r.episodes,
        r.success_rate,
        r.collision_rate,
        r.timeout_rate,
        r.success_ci95[0],
        r.success_ci95[1]
    )
}

/// The summary as a table for the terminal.
pub fn summary_table(s: &Summary) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<8} {:>8} {:>8} {:>9} {:>8}   {:<16}   time on success (s)",
        "tier", "episodes", "success", "collision", "timeout", "success 95% CI"
    );
    for (name, r) in &s.tiers {
        let _ = writeln!(out, "{}", rate_line(name.name(), r));
    }
    let _ = writeln!(out, "{}", rate_line("overall", &s.overall));
    if let Some(b) = &s.barn {
        let _ = writeln!(
            out,
            "BARN score over {} worlds: {:.4} [{:.4}, {:.4}] with k = 2 (of 0.5), {:.4} [{:.4}, {:.4}] with k = 4 (of 0.25); mean optimal time {:.2} s",
            b.worlds,
            b.score_k2,
            b.score_k2_ci95[0],
            b.score_k2_ci95[1],
            b.score_k4,
            b.score_k4_ci95[0],
            b.score_k4_ci95[1],
            b.optimal_time_mean
        );
    }
    if s.overall.collisions > 0 {
        let _ = writeln!(
            out,
            "collisions: {} with an obstacle, {} with a wall",
            s.overall.collisions - s.overall.wall_collisions,
            s.overall.wall_collisions
        );
    }
    if let Some(a) = &s.obstacle_contacts {
        let _ = writeln!(
            out,
            "  with an obstacle: {} of {} closed by the obstacle; robot standing {}, backing {}; \
             obstacle ahead {}, beside {}, behind {}",
            a.obstacle_closed,
            a.count,
            a.robot_standing,
            a.robot_backing,
            a.ahead,
            a.beside,
            a.behind,
        );
        if !a.by_source.is_empty() {
            let parts: Vec<String> = a
                .by_source
                .iter()
                .map(|s| format!("{} {} ({} standing)", s.source.name(), s.count, s.standing))
                .collect();
            let _ = writeln!(out, "  command in force: {}", parts.join(", "));
        }
    }
    if s.overall.episodes_with_invalid_commands > 0 {
        let _ = writeln!(
            out,
            "warning: {} episode(s) had non-finite planner commands (replaced by a stop)",
            s.overall.episodes_with_invalid_commands
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_and_leaves_no_temporaries() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        let names: Vec<_> = std::fs::read_dir(d.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
    }
}
