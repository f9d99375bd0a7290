//! `dyna-lflh hallucinate plot`: the paper's Figure 3 and the training curves, as PNG and SVG.
//!
//! Figure 3 shows, for one plan window, the robot's recorded trajectory in x-y-time and the
//! cylinders the hallucinated obstacles sweep through x-y-time (a moving circle sweeps a
//! slanted cylinder, a static ellipse an upright one), one panel per model (for example
//! models of 1 to 5 obstacles).

use crate::halluc::{load_model, prepared_windows};
use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use lflh_learn::Device;
use lflh_learn::decoder::Shape;
use lflh_learn::halluc::data::{Prepared, centre_at};
use lflh_learn::halluc::sample::{SampleConfig, sample};
use lflh_learn::halluc::train::{LossTerms, Trainer};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Makes the font the figures name (`sans-serif`: DejaVu Sans, compiled in) known to
/// plotters' text renderer, once per process. The figures then need no system font and no
/// fontconfig, and render the same on every machine.
pub fn register_fonts() -> Result<()> {
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        [FontStyle::Normal, FontStyle::Bold]
            .into_iter()
            .zip([dejavu::sans::regular(), dejavu::sans::bold()])
            .all(|(style, bytes)| {
                plotters::style::register_font("sans-serif", style, bytes).is_ok()
            })
    });
    anyhow::ensure!(ok, "the compiled-in DejaVu Sans font could not be read");
    Ok(())
}

/// Renders `$draw(&root)` to `<stem>.png` and `<stem>.svg`, each written to a temporary name
/// first and then renamed, so that no half-drawn figure is left behind. (A macro, as the
/// drawing functions are generic over the backend.)
macro_rules! render {
    ($stem:expr, $size:expr, $draw:expr) => {{
        crate::figures::register_fonts()?;
        let stem: &Path = $stem;
        let png = stem.with_extension("png");
        let tmp = stem.with_extension("tmp.png");
        {
            let root = BitMapBackend::new(&tmp, $size).into_drawing_area();
            root.fill(&WHITE).map_err(|e| anyhow!("{e:?}"))?;
            $draw(&root)?;
            root.present()
                .map_err(|e| anyhow!("{}: {e:?}", png.display()))?;
        }
        std::fs::rename(&tmp, &png).with_context(|| format!("cannot write {}", png.display()))?;
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, $size).into_drawing_area();
            root.fill(&WHITE).map_err(|e| anyhow!("{e:?}"))?;
            $draw(&root)?;
            root.present().map_err(|e| anyhow!("{e:?}"))?;
        }
        crate::output::write_atomic(&stem.with_extension("svg"), svg.as_bytes())?;
    }};
}

/// Arguments of `hallucinate plot`.
#[derive(Debug, Clone, Args, serde::Serialize)]
pub struct PlotArgs {
    /// Training directories, one panel each (repeat the flag, e.g. models of 1 … 5 obstacles).
    #[arg(long = "model", value_name = "DIR", required = true)]
    pub models: Vec<PathBuf>,
    /// The recording whose window is shown.
    #[arg(long, value_name = "FILE", default_value = "runs/data/recording.csv")]
    pub recording: PathBuf,
    /// Index (recording sample) of the window's t = 0 [default: the window that turns most].
    #[arg(long)]
    pub window: Option<usize>,
    /// Seed of the drawn sets.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory (figure3.png/.svg, training_curves.png/.svg).
    #[arg(long, value_name = "DIR", default_value = "runs/halluc/figures")]
    pub out: PathBuf,
}

/// An obstacle's outline at a number of times: (time, outline points).
type Rings = Vec<(f64, Vec<(f64, f64)>)>;

/// One panel of Figure 3.
struct Panel {
    title: String,
    /// Robot positions (x, y) at the label times 0 … 2.1 s.
    robot: Vec<(f64, f64, f64)>,
    /// Per obstacle, rings of (x, y) at a number of times.
    rings: Vec<Rings>,
}

/// Runs `hallucinate plot`.
pub fn run(a: &PlotArgs) -> Result<()> {
    let device = Device::default();
    let models: Vec<(String, Trainer)> = a
        .models
        .iter()
        .map(|d| Ok((label(d), load_model(d, device.clone())?)))
        .collect::<Result<_>>()?;
    let floor = models[0].1.cfg.loc_var_floor;
    let data = prepared_windows(&a.recording, floor)?;
    let win: &Prepared = match a.window {
        Some(i) => data.iter().find(|p| p.index == i).with_context(|| {
            format!(
                "{}: sample {i} is not the t = 0 of a complete window (windows run from {} to {})",
                a.recording.display(),
                data[0].index,
                data[data.len() - 1].index
            )
        })?,
        None => data
            .iter()
            .max_by(|p, q| turn(p).total_cmp(&turn(q)))
            .expect("at least one window"),
    };
    let mut panels = Vec::new();
    for (name, m) in &models {
        let scfg = SampleConfig {
            samples_per_window: 1,
            seed: a.seed,
            ..SampleConfig::default()
        };
        let (sets, _) = sample(
            &m.model,
            m.cfg.kind,
            m.cfg.radius,
            std::slice::from_ref(win),
            &scfg,
            &device,
            &mut |_| {},
        );
        let set = sets.first().ok_or_else(|| {
            anyhow!(
                "{name}: no collision-free obstacle set for window {} in 10 draws",
                win.index
            )
        })?;
        let robot: Vec<(f64, f64, f64)> = win
            .target
            .pos
            .iter()
            .enumerate()
            .map(|(k, p)| (p.x, k as f64 * 0.02, p.y))
            .collect();
        let rings = set
            .obstacles
            .iter()
            .map(|o| {
                (0..=8)
                    .map(|s| {
                        let t = s as f64 * 2.1 / 8.0;
                        let c = centre_at(o, t);
                        let (ra, rb) = match o.shape {
                            Shape::Circle(r) => (r, r),
                            Shape::Ellipse([a, b]) => (a, b),
                        };
                        let ring = (0..=32)
                            .map(|k| {
                                let th = k as f64 * std::f64::consts::TAU / 32.0;
                                (c[0] + ra * th.cos(), c[1] + rb * th.sin())
                            })
                            .collect();
                        (t, ring)
                    })
                    .collect()
            })
            .collect();
        panels.push(Panel {
            title: format!(
                "{name} ({} obstacle{})",
                m.cfg.obstacles,
                if m.cfg.obstacles == 1 { "" } else { "s" }
            ),
            robot,
            rings,
        });
    }
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let size = (460 * panels.len() as u32, 480);
    render!(&a.out.join("figure3"), size, |root| figure3(
        root, &panels, win.index
    ));
    let histories: Vec<(String, Vec<LossTerms>)> = models
        .iter()
        .map(|(n, m)| (n.clone(), m.history.clone()))
        .collect();
    if histories.iter().all(|(_, h)| h.is_empty()) {
        bail!("the models have no training history to plot");
    }
    render!(&a.out.join("training_curves"), (1200, 400), |root| curves(
        root, &histories
    ));
    for f in [
        "figure3.png",
        "figure3.svg",
        "training_curves.png",
        "training_curves.svg",
    ] {
        println!("wrote {}", a.out.join(f).display());
    }
    Ok(())
}

/// How much a window turns: the mean |ω| of its label.
fn turn(p: &Prepared) -> f64 {
    p.target.omega.iter().map(|w| w.abs()).sum::<f64>() / p.target.omega.len() as f64
}

/// A model's name for legends: its directory name.
fn label(dir: &Path) -> String {
    dir.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| dir.display().to_string())
}

const COLOURS: [RGBColor; 5] = [
    RGBColor(214, 39, 40),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

fn figure3<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    panels: &[Panel],
    window: usize,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("{e:?}");
    let areas = root.split_evenly((1, panels.len()));
    // One x-y extent for every panel, so that they compare: the robot's path with 2 m around
    // it, square (obstacles farther away are cut off at the edge).
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for &(x, _, y) in &panels[0].robot {
        lo = [lo[0].min(x), lo[1].min(y)];
        hi = [hi[0].max(x), hi[1].max(y)];
    }
    let half = ((hi[0] - lo[0]).max(hi[1] - lo[1]) / 2.0 + 2.0).max(2.5);
    let mid = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let (lo, hi) = (
        [mid[0] - half, mid[1] - half],
        [mid[0] + half, mid[1] + half],
    );
    let pad = 0.0;
    let inside = |x: f64, y: f64| x >= lo[0] && x <= hi[0] && y >= lo[1] && y <= hi[1];
    for (area, p) in areas.iter().zip(panels) {
        let mut chart = ChartBuilder::on(area)
            .caption(&p.title, ("sans-serif", 18))
            .margin(10)
            .build_cartesian_3d(lo[0] - pad..hi[0] + pad, 0.0..2.1, lo[1] - pad..hi[1] + pad)
            .map_err(e)?;
        chart.with_projection(|mut pb| {
            pb.pitch = 0.35;
            pb.yaw = 0.6;
            pb.scale = 0.85;
            pb.into_matrix()
        });
        chart
            .configure_axes()
            .x_labels(5)
            .y_labels(4)
            .z_labels(5)
            .draw()
            .map_err(e)?;
        for (i, o) in p.rings.iter().enumerate() {
            let c = COLOURS[i % COLOURS.len()];
            for (t, ring) in o {
                if !ring.iter().all(|&(x, y)| inside(x, y)) {
                    continue;
                }
                chart
                    .draw_series(LineSeries::new(
                        ring.iter().map(|&(x, y)| (x, *t, y)),
                        c.mix(0.6).stroke_width(1),
                    ))
                    .map_err(e)?;
            }
            // Generators of the swept cylinder: the same ring point through time.
            for k in (0..ring_len(o)).step_by(4) {
                let pts: Vec<(f64, f64, f64)> = o
                    .iter()
                    .map(|(t, ring)| (ring[k].0, *t, ring[k].1))
                    .filter(|&(x, _, y)| inside(x, y))
                    .collect();
                chart
                    .draw_series(LineSeries::new(pts, c.mix(0.35).stroke_width(1)))
                    .map_err(e)?;
            }
        }
        chart
            .draw_series(LineSeries::new(
                p.robot.iter().copied(),
                BLUE.stroke_width(3),
            ))
            .map_err(e)?
            .label("robot")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLUE.stroke_width(3)));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .draw()
            .map_err(e)?;
    }
    root.draw(&Text::new(
        format!("window at sample {window}; axes x, time (s), y (m, body frame)"),
        (10, 5),
        ("sans-serif", 13),
    ))
    .map_err(e)?;
    Ok(())
}

fn ring_len(o: &[(f64, Vec<(f64, f64)>)]) -> usize {
    o.first().map(|(_, r)| r.len()).unwrap_or(0)
}

fn curves<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    histories: &[(String, Vec<LossTerms>)],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("{e:?}");
    type Get = fn(&LossTerms) -> f64;
    let terms: [(&str, Get); 3] = [
        ("reconstruction", |t| t.recon),
        ("location prior", |t| t.loc),
        ("collision regulariser", |t| t.coll),
    ];
    let areas = root.split_evenly((1, terms.len()));
    let epochs = histories
        .iter()
        .map(|(_, h)| h.len())
        .max()
        .unwrap_or(1)
        .max(2);
    for (area, (name, get)) in areas.iter().zip(terms) {
        let vals: Vec<f64> = histories
            .iter()
            .flat_map(|(_, h)| h.iter().map(get))
            .filter(|v| v.is_finite())
            .collect();
        let lo = vals.iter().copied().fold(f64::INFINITY, f64::min).min(0.0);
        let hi = vals
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
            .max(lo + 1e-6);
        let mut chart = ChartBuilder::on(area)
            .caption(name, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0..epochs, lo..hi * 1.05)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("epoch (10 batches)")
            .draw()
            .map_err(e)?;
        for (i, (label, h)) in histories.iter().enumerate() {
            let c = COLOURS[i % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(
                    h.iter()
                        .map(|t| (t.epoch, get(t)))
                        .filter(|p| p.1.is_finite()),
                    c.stroke_width(1),
                ))
                .map_err(e)?
                .label(label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(e)?;
    }
    Ok(())
}

/// One distribution of the encounter figure: a label and its encounters.
pub type Distribution<'a> = (String, &'a [lflh_learn::halluc::stats::Encounter]);

/// Writes the encounter histograms (speed, heading relative to the robot, closest approach,
/// time of closest approach), one line per distribution, to `<stem>.png` and `<stem>.svg`.
pub fn encounter_figure(stem: &Path, dists: &[Distribution]) -> Result<()> {
    render!(stem, (1400, 380), |root| encounter_panels(root, dists));
    Ok(())
}

fn encounter_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    dists: &[Distribution],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    use lflh_learn::halluc::stats::{Encounter, histogram};
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("{e:?}");
    type Get = fn(&Encounter) -> f64;
    let panels: [(&str, Get, f64, f64, usize); 4] = [
        ("speed (m/s)", |x| x.speed, 0.0, 2.5, 25),
        (
            "heading relative to the robot (deg)",
            |x| x.heading_deg,
            -180.0,
            180.0,
            24,
        ),
        (
            "closest approach, surface (m)",
            |x| x.closest,
            -0.5,
            2.0,
            25,
        ),
        (
            "time of closest approach (s)",
            |x| x.closest_time,
            0.0,
            2.1,
            21,
        ),
    ];
    let areas = root.split_evenly((1, panels.len()));
    for (pi, (area, (name, get, lo, hi, bins))) in areas.iter().zip(panels).enumerate() {
        let hists: Vec<Vec<f64>> = dists
            .iter()
            .map(|(_, d)| histogram(d.iter().map(get), lo, hi, bins))
            .collect();
        let top = hists
            .iter()
            .flatten()
            .copied()
            .fold(0.0f64, f64::max)
            .max(1e-3);
        let mut chart = ChartBuilder::on(area)
            .caption(name, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(45)
            .build_cartesian_2d(lo..hi, 0.0..top * 1.1)
            .map_err(e)?;
        chart.configure_mesh().y_desc("share").draw().map_err(e)?;
        let w = (hi - lo) / bins as f64;
        for (i, ((label, _), h)) in dists.iter().zip(&hists).enumerate() {
            let c = COLOURS[i % COLOURS.len()];
            // A step line per distribution, so that overlapping ones stay readable.
            let mut pts = Vec::with_capacity(2 * bins);
            for (k, v) in h.iter().enumerate() {
                pts.push((lo + k as f64 * w, *v));
                pts.push((lo + (k + 1) as f64 * w, *v));
            }
            chart
                .draw_series(LineSeries::new(pts, c.stroke_width(2)))
                .map_err(e)?
                .label(label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c));
        }
        // One legend, in the speed panel's upper right (the others read the same colours).
        if pi == 0 {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 11))
                .draw()
                .map_err(e)?;
        }
    }
    Ok(())
}

/// `barn_difficulty.png` and `.svg` in `dir`: each method's success rate (left) and BARN
/// score at k = 2 (right) per difficulty bin of the test worlds.
pub fn barn_difficulty(
    dir: &Path,
    curves: &[lflh_sim::barn_report::DifficultyCurve],
) -> Result<()> {
    let palette = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
    ];
    let xs = curves.iter().flat_map(|c| c.points.iter().map(|p| p.0));
    let (lo, hi) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });
    let (lo, hi) = if lo < hi {
        (lo - 0.05, hi + 0.05)
    } else {
        (-1.0, 1.0)
    };
    macro_rules! draw {
        ($root:expr) => {{
            let root = $root;
            root.fill(&WHITE).map_err(|e| anyhow!("{e:?}"))?;
            let panels = root.split_evenly((1, 2));
            for (k, panel) in panels.iter().enumerate() {
                let (title, top) = if k == 0 {
                    ("BARN success rate", 1.05)
                } else {
                    ("BARN score, k = 2 (ceiling 0.5)", 0.5)
                };
                let mut chart = ChartBuilder::on(panel)
                    .caption(title, ("sans-serif", 18))
                    .margin(12)
                    .x_label_area_size(40)
                    .y_label_area_size(50)
                    .build_cartesian_2d(lo..hi, 0f64..top)
                    .map_err(|e| anyhow!("{e:?}"))?;
                chart
                    .configure_mesh()
                    .x_desc("difficulty (mean signed normalised metric)")
                    .y_desc(if k == 0 { "success rate" } else { "score" })
                    .draw()
                    .map_err(|e| anyhow!("{e:?}"))?;
                for (i, c) in curves.iter().enumerate() {
                    let col = palette[i % palette.len()];
                    let pts: Vec<(f64, f64)> = c
                        .points
                        .iter()
                        .map(|p| (p.0, if k == 0 { p.1 } else { p.2 }))
                        .collect();
                    chart
                        .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
                        .map_err(|e| anyhow!("{e:?}"))?
                        .label(c.label.clone())
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 14, y)], col.stroke_width(2))
                        });
                    chart
                        .draw_series(pts.iter().map(|&p| Circle::new(p, 3, col.filled())))
                        .map_err(|e| anyhow!("{e:?}"))?;
                }
                if k == 1 {
                    chart
                        .configure_series_labels()
                        .label_font(("sans-serif", 11))
                        .background_style(WHITE.mix(0.85))
                        .border_style(BLACK)
                        .draw()
                        .map_err(|e| anyhow!("{e:?}"))?;
                }
            }
            root.present().map_err(|e| anyhow!("{e:?}"))?;
        }};
    }
    register_fonts()?;
    let size = (1280, 520);
    let tmp = dir.join("barn_difficulty.tmp.png");
    draw!(BitMapBackend::new(&tmp, size).into_drawing_area());
    std::fs::rename(&tmp, dir.join("barn_difficulty.png"))
        .with_context(|| format!("cannot write {}", dir.join("barn_difficulty.png").display()))?;
    let mut svg = String::new();
    draw!(SVGBackend::with_string(&mut svg, size).into_drawing_area());
    lflh_io::atomic::write_atomic(&dir.join("barn_difficulty.svg"), svg.as_bytes())?;
    Ok(())
}
