//! The BARN table of a study: every method's success, collision and timeout rates, mean
//! traversal time and official score (k = 2 and k = 4) with intervals, learned methods as the
//! mean ± sd over their training seeds; and success and score against the worlds'
//! difficulty ([`crate::barn::BarnWorld::difficulty`]), for the figure.

use crate::barn::BarnScore;
use crate::episode::Outcome;
use crate::suite::{EpisodeRow, Summary};
use lflh_core::stats::mean_sd;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// One method's BARN runs: its label and, per training seed (one for a planner without
/// training), the run's summary and rows.
#[derive(Debug, Clone)]
pub struct MethodRuns {
    /// The method's name in the report.
    pub label: String,
    /// Per seed: the summary and the episode rows of its run.
    pub runs: Vec<(Summary, Vec<EpisodeRow>)>,
}

fn score_of(s: &Summary) -> BarnScore {
    s.barn.clone().unwrap_or(BarnScore {
        worlds: 0,
        score_k2: 0.0,
        score_k2_ci95: [0.0; 2],
        score_k4: 0.0,
        score_k4_ci95: [0.0; 2],
        optimal_time_mean: 0.0,
    })
}

impl MethodRuns {
    /// A method's runs read from finished `eval --suite barn` directories (one per training
    /// seed), the score recomputed from the rows by this build's rule (a run written by an
    /// earlier build may hold an older form of the interval).
    pub fn load(label: &str, dirs: &[std::path::PathBuf]) -> Result<MethodRuns, crate::LoadError> {
        let runs = dirs
            .iter()
            .map(|d| {
                let mut summary = crate::runner::read_summary(d)?;
                let rows = crate::runner::read_rows(d)?;
                summary.barn = crate::suite::barn_score(&rows);
                Ok((summary, rows))
            })
            .collect::<Result<_, crate::LoadError>>()?;
        Ok(MethodRuns {
            label: label.to_string(),
            runs,
        })
    }

    /// A rate or score over the seeds as a table cell: the value with its 95 % interval for
    /// one run, mean ± sd over several.
    fn cell(&self, f: impl Fn(&Summary) -> (f64, [f64; 2])) -> String {
        let v: Vec<(f64, [f64; 2])> = self.runs.iter().map(|(s, _)| f(s)).collect();
        if let [(x, ci)] = v.as_slice() {
            format!("{x:.3} [{:.3}, {:.3}]", ci[0], ci[1])
        } else {
            let xs: Vec<f64> = v.iter().map(|p| p.0).collect();
            let (m, sd) = mean_sd(&xs);
            format!("{m:.3} ± {sd:.3}")
        }
    }

    fn plain(&self, f: impl Fn(&Summary) -> Option<f64>, digits: usize) -> String {
        let v: Vec<f64> = self.runs.iter().filter_map(|(s, _)| f(s)).collect();
        if v.is_empty() {
            return "–".into();
        }
        let (m, sd) = mean_sd(&v);
        if v.len() > 1 {
            format!("{m:.digits$} ± {sd:.digits$}")
        } else {
            format!("{m:.digits$}")
        }
    }
}

/// The markdown table of `methods`.
pub fn table_markdown(methods: &[MethodRuns]) -> String {
    let mut md = String::from(
        "| method | seeds | episodes | success | collision | timeout | mean time (s) | score, k = 2 | score, k = 4 |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for m in methods {
        let episodes = m.runs.first().map_or(0, |(s, _)| s.overall.episodes);
        let _ = writeln!(
            md,
            "| {} | {} | {episodes} | {} | {} | {} | {} | {} | {} |",
            m.label,
            m.runs.len(),
            m.cell(|s| (s.overall.success_rate, s.overall.success_ci95)),
            m.plain(|s| Some(s.overall.collision_rate), 3),
            m.plain(|s| Some(s.overall.timeout_rate), 3),
            m.plain(|s| s.overall.time_success_mean, 1),
            m.cell(|s| {
                let b = score_of(s);
                (b.score_k2, b.score_k2_ci95)
            }),
            m.cell(|s| {
                let b = score_of(s);
                (b.score_k4, b.score_k4_ci95)
            }),
        );
    }
    md
}

/// The table's data, one line per method and seed.
pub fn table_csv(methods: &[MethodRuns]) -> String {
    let mut s = String::from(
        "method,seed,episodes,success_rate,success_ci_low,success_ci_high,collision_rate,timeout_rate,time_on_success_mean_s,score_k2,score_k2_ci_low,score_k2_ci_high,score_k4,score_k4_ci_low,score_k4_ci_high\n",
    );
    for m in methods {
        for (k, (sum, _)) in m.runs.iter().enumerate() {
            let o = &sum.overall;
            let b = score_of(sum);
            let _ = writeln!(
                s,
                "{},{k},{},{:.4},{:.4},{:.4},{:.4},{:.4},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
                csv_field(&m.label),
                o.episodes,
                o.success_rate,
                o.success_ci95[0],
                o.success_ci95[1],
                o.collision_rate,
                o.timeout_rate,
                o.time_success_mean
                    .map(|t| format!("{t:.2}"))
                    .unwrap_or_default(),
                b.score_k2,
                b.score_k2_ci95[0],
                b.score_k2_ci95[1],
                b.score_k4,
                b.score_k4_ci95[0],
                b.score_k4_ci95[1],
            );
        }
    }
    s
}

/// A CSV field, quoted when it holds a comma or a quote.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Per method, per world index: (successes, trials, summed trial scores at k = 2 and k = 4),
/// over all its seeds' rows.
fn per_world(m: &MethodRuns) -> BTreeMap<i64, (usize, usize, f64, f64)> {
    let mut per: BTreeMap<i64, (usize, usize, f64, f64)> = BTreeMap::new();
    for (_, rows) in &m.runs {
        for r in rows {
            let e = per.entry(r.world_index).or_default();
            let ok = r.outcome == Outcome::Success;
            let ot = r.optimal_time_s.unwrap_or(0.0);
            e.0 += usize::from(ok);
            e.1 += 1;
            e.2 += crate::barn::trial_score(ok, r.time_s, ot, 2.0);
            e.3 += crate::barn::trial_score(ok, r.time_s, ot, 4.0);
        }
    }
    per
}

/// The per-world table: one line per world that any method ran, with the world's difficulty
/// metrics (`metrics_N.npy`, [`crate::barn::METRIC_NAMES`]) and their one-number summary
/// ([`crate::barn::BarnWorld::difficulty`]; empty where a world has none), then per method its
/// success rate and mean score at k = 2 and k = 4 in that world (over every trial of every
/// seed; empty where the method did not run the world).
pub fn per_world_csv(methods: &[MethodRuns], worlds: &[crate::barn::BarnWorld]) -> String {
    let by_index: BTreeMap<i64, &crate::barn::BarnWorld> = worlds
        .iter()
        .filter_map(|w| Some((w.index? as i64, w)))
        .collect();
    let tables: Vec<_> = methods.iter().map(per_world).collect();
    let ids: std::collections::BTreeSet<i64> =
        tables.iter().flat_map(|t| t.keys().copied()).collect();
    let mut s = String::from("world");
    for name in crate::barn::METRIC_NAMES {
        let _ = write!(s, ",{name}");
    }
    s.push_str(",difficulty");
    for m in methods {
        let l = csv_field(&m.label);
        let _ = write!(s, ",{l} success,{l} score_k2,{l} score_k4");
    }
    s.push('\n');
    for id in ids {
        let _ = write!(s, "{id}");
        let w = by_index.get(&id);
        match w.and_then(|w| w.metrics) {
            Some(m) => m.iter().for_each(|v| {
                let _ = write!(s, ",{v}");
            }),
            None => s.push_str(",,,,,"),
        }
        match w.and_then(|w| w.difficulty()) {
            Some(d) => {
                let _ = write!(s, ",{d:.4}");
            }
            None => s.push(','),
        }
        for t in &tables {
            match t.get(&id) {
                Some(&(ok, n, k2, k4)) => {
                    let n = n as f64;
                    let _ = write!(s, ",{:.4},{:.4},{:.4}", ok as f64 / n, k2 / n, k4 / n);
                }
                None => s.push_str(",,,"),
            }
        }
        s.push('\n');
    }
    s
}

/// The page `barn-report` writes (`barn.md`) around the table `table` ([`table_markdown`]),
/// with the figure and the data files it links.
pub fn page_markdown(table: &str) -> String {
    format!(
        "# Static BARN\n\nThe BARN Challenge task (start (−2.25, 3), goal 10 m ahead, clock from 0.1 m of travel, 100 s), the global path re-planned on what the LiDAR has seen. With several training seeds a cell is the mean ± sd over them, with one the value and its 95 % interval (success: Wilson; score: normal, over the worlds). Score: per trial success × OT / clip(AT, k·OT, 8·OT), the mean over worlds of the per-world means.\n\n{table}\n![success and score against difficulty](barn_difficulty.png)\n\nData: [barn.csv](barn.csv), per world with the dataset's difficulty metrics [barn_worlds.csv](barn_worlds.csv), [SVG](barn_difficulty.svg). Difficulty: the mean of the dataset's five normalised metrics, each signed so that larger is harder; the worlds in five bins of equal size.\n"
    )
}

/// One method's success rate and score (k = 2) per difficulty bin, averaged over its seeds.
#[derive(Debug, Clone, PartialEq)]
pub struct DifficultyCurve {
    /// The method.
    pub label: String,
    /// Per bin: (mean difficulty of its worlds, success rate, score with k = 2).
    pub points: Vec<(f64, f64, f64)>,
}

/// Each world's one-number difficulty ([`crate::barn::BarnWorld::difficulty`]) by world
/// index, for [`by_difficulty`].
pub fn difficulty_by_index(worlds: &[crate::barn::BarnWorld]) -> BTreeMap<i64, f64> {
    worlds
        .iter()
        .filter_map(|w| Some((w.index? as i64, w.difficulty()?)))
        .collect()
}

/// Success and score against difficulty: the worlds run (those with a difficulty in
/// `difficulty`, by world index) are split into `bins` bins of equal size by difficulty;
/// in each, a method's success rate and its mean per-world score at k = 2 (over its seeds).
pub fn by_difficulty(
    methods: &[MethodRuns],
    difficulty: &BTreeMap<i64, f64>,
    bins: usize,
) -> Vec<DifficultyCurve> {
    methods
        .iter()
        .map(|m| {
            let mut worlds: Vec<(f64, f64, f64)> = per_world(m)
                .iter()
                .filter_map(|(w, &(s, n, sc, _))| {
                    difficulty
                        .get(w)
                        .map(|&d| (d, s as f64 / n as f64, sc / n as f64))
                })
                .collect();
            worlds.sort_by(|a, b| a.0.total_cmp(&b.0));
            let bins = bins.clamp(1, worlds.len().max(1));
            let points = (0..bins)
                .filter_map(|b| {
                    let (lo, hi) = (b * worlds.len() / bins, (b + 1) * worlds.len() / bins);
                    let part = &worlds[lo..hi];
                    (!part.is_empty()).then(|| {
                        let n = part.len() as f64;
                        (
                            part.iter().map(|p| p.0).sum::<f64>() / n,
                            part.iter().map(|p| p.1).sum::<f64>() / n,
                            part.iter().map(|p| p.2).sum::<f64>() / n,
                        )
                    })
                })
                .collect();
            DifficultyCurve {
                label: m.label.clone(),
                points,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::Tier;

    fn row(w: i64, ok: bool, t: f64) -> EpisodeRow {
        EpisodeRow {
            suite: "barn".into(),
            world: format!("world_{w}"),
            world_index: w,
            tier: Tier::Other,
            trial: 0,
            obstacles: 1,
            outcome: if ok {
                Outcome::Success
            } else {
                Outcome::Collision
            },
            time_s: t,
            path_length_m: 10.0,
            min_clearance_m: 0.1,
            invalid_commands: 0,
            phase_offset_s: 0.0,
            contact: None,
            contact_detail: None,
            optimal_time_s: Some(6.0),
        }
    }

    #[test]
    fn bins_split_the_worlds_by_difficulty() {
        // Four worlds, the two easy ones passed at 12 s (score 0.5), the hard ones failed.
        let rows = vec![
            row(0, true, 12.0),
            row(1, true, 12.0),
            row(2, false, 5.0),
            row(3, false, 5.0),
        ];
        let s = Summary::new("barn", "p", 0, 1, &rows);
        let m = MethodRuns {
            label: "p".into(),
            runs: vec![(s, rows)],
        };
        let d: BTreeMap<i64, f64> = [(0, -1.0), (1, -0.5), (2, 0.5), (3, 1.0)].into();
        let c = by_difficulty(std::slice::from_ref(&m), &d, 2);
        assert_eq!(c[0].points, vec![(-0.75, 1.0, 0.5), (0.75, 0.0, 0.0)]);
        let md = table_markdown(std::slice::from_ref(&m));
        assert!(md.contains("| p | 1 | 4 | 0.500 ["), "{md}");
        // Score k = 2: (0.5 + 0.5 + 0 + 0) / 4 worlds.
        assert!(md.contains("| 0.250 ["), "{md}");
        // Per world: 12 s against OT 6 s is 0.5 at k = 2 and 6 / clip(12, 24, 48) = 0.25 at
        // k = 4; a world without a dataset entry keeps empty metric cells.
        let w = crate::barn::BarnWorld {
            index: Some(1),
            name: "world_1".into(),
            cylinders: Vec::new(),
            path: Vec::new(),
            path_source: crate::barn::PathSource::Dataset,
            metrics: Some([1.0, 2.0, 3.0, 4.0, 5.0]),
            norm_metrics: Some([0.0; 5]),
        };
        let csv = per_world_csv(&[m], &[w]);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 5, "{csv}");
        assert!(
            lines[0].starts_with("world,")
                && lines[0].ends_with(",difficulty,p success,p score_k2,p score_k4"),
            "{csv}"
        );
        assert_eq!(lines[1], "0,,,,,,,1.0000,0.5000,0.2500");
        assert_eq!(lines[2], "1,1,2,3,4,5,0.0000,1.0000,0.5000,0.2500");
        assert_eq!(lines[3], "2,,,,,,,0.0000,0.0000,0.0000");
    }
}
