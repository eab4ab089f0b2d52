//! PNG line plots for the examples (plotters, bitmap backend).

use anyhow::{Result, anyhow, bail};
use plotters::prelude::*;
use std::sync::OnceLock;

/// Places where a TrueType sans-serif font is commonly installed.
const FONT_PATHS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
];

/// Registers a system font as plotters' `sans-serif` once per process.
/// Set `VISION_RACING_FONT` to a `.ttf` path to choose another.
pub fn ensure_font() -> Result<()> {
    static DONE: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    let r = DONE.get_or_init(|| {
        let custom = std::env::var("VISION_RACING_FONT").ok();
        let candidates = custom.iter().map(String::as_str).chain(FONT_PATHS);
        for path in candidates {
            if let Ok(bytes) = std::fs::read(path) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return Ok(());
                }
            }
        }
        Err(format!(
            "no TrueType font found for plot labels (looked in {FONT_PATHS:?}); \
             install one (Debian: apt-get install fonts-dejavu-core) or set VISION_RACING_FONT"
        ))
    });
    match r {
        Ok(()) => Ok(()),
        Err(e) => bail!("{e}"),
    }
}

/// One named curve: `(x, y)` points.
#[derive(Clone, Debug, Default)]
pub struct Series {
    /// Legend label.
    pub name: String,
    /// The points.
    pub points: Vec<(f64, f64)>,
}

impl Series {
    /// A series from a label and points.
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points,
        }
    }
}

/// One panel of a figure: a title, axis labels and its curves.
#[derive(Clone, Debug, Default)]
pub struct Panel {
    /// Panel title.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// Curves drawn in this panel.
    pub series: Vec<Series>,
}

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

fn bounds(series: &[Series]) -> ((f64, f64), (f64, f64)) {
    let mut x = (f64::INFINITY, f64::NEG_INFINITY);
    let mut y = (f64::INFINITY, f64::NEG_INFINITY);
    for s in series {
        for &(px, py) in &s.points {
            if px.is_finite() && py.is_finite() {
                x = (x.0.min(px), x.1.max(px));
                y = (y.0.min(py), y.1.max(py));
            }
        }
    }
    if !x.0.is_finite() {
        return ((0.0, 1.0), (0.0, 1.0));
    }
    let pad = |(lo, hi): (f64, f64)| {
        let d = (hi - lo).max(1e-6) * 0.05;
        (lo - d, hi + d)
    };
    (pad(x), pad(y))
}

/// Writes `panels` stacked vertically into a PNG of `width × height` pixels.
pub fn line_panels(
    path: impl AsRef<std::path::Path>,
    panels: &[Panel],
    width: u32,
    height: u32,
) -> Result<()> {
    ensure_font()?;
    let path = path.as_ref();
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let areas = root.split_evenly((panels.len().max(1), 1));
    for (panel, area) in panels.iter().zip(areas.iter()) {
        let ((x0, x1), (y0, y1)) = bounds(&panel.series);
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(55)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc(panel.x_label.as_str())
            .y_desc(panel.y_label.as_str())
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        for (i, s) in panel.series.iter().enumerate() {
            let c = COLORS[i % COLORS.len()];
            chart
                .draw_series(LineSeries::new(s.points.iter().copied(), c.stroke_width(2)))
                .map_err(|e| anyhow!("{e}"))?
                .label(s.name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
    }
    root.present()
        .map_err(|e| anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}

/// A gate to draw in [`trajectories_png`].
#[derive(Clone, Copy, Debug)]
pub struct GateDraw {
    /// Centre (m).
    pub center: [f32; 3],
    /// Traversal direction (unit).
    pub axis: [f32; 3],
    /// Half of the outer side of the frame (m).
    pub half_width: f32,
}

/// Writes a top view (x–y) and a side view (x–z) of trajectories with the
/// gates (blue bars, gate index beside) to a PNG; equal axis scales.
pub fn trajectories_png(
    path: impl AsRef<std::path::Path>,
    title: &str,
    gates: &[GateDraw],
    trajectories: &[Vec<[f32; 3]>],
    bounds_min: [f32; 3],
    bounds_max: [f32; 3],
) -> Result<()> {
    views_png(
        path,
        title,
        gates,
        trajectories,
        None,
        bounds_min,
        bounds_max,
    )
}

/// [`trajectories_png`] for one trajectory coloured by `speed` (one value
/// per point; blue slow, red fast), the range written in the title.
pub fn speed_trajectory_png(
    path: impl AsRef<std::path::Path>,
    title: &str,
    gates: &[GateDraw],
    points: &[[f32; 3]],
    speed: &[f32],
    bounds_min: [f32; 3],
    bounds_max: [f32; 3],
) -> Result<()> {
    views_png(
        path,
        title,
        gates,
        &[points.to_vec()],
        Some(speed),
        bounds_min,
        bounds_max,
    )
}

fn views_png(
    path: impl AsRef<std::path::Path>,
    title: &str,
    gates: &[GateDraw],
    trajectories: &[Vec<[f32; 3]>],
    speed: Option<&[f32]>,
    bounds_min: [f32; 3],
    bounds_max: [f32; 3],
) -> Result<()> {
    ensure_font()?;
    let path = path.as_ref();
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let (w, h_top, h_side) = (1000u32, 700u32, 330u32);
    let root = BitMapBackend::new(path, (w, h_top + h_side)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let (top, side) = root.split_vertically(h_top);
    let views: [(
        &DrawingArea<BitMapBackend, plotters::coord::Shift>,
        usize,
        usize,
        String,
    ); 2] = [
        (&top, 0, 1, format!("{title}: top view (x–y, m)")),
        (&side, 0, 2, "side view (x–z, m)".to_string()),
    ];
    for (area, a, b, caption) in views {
        let (lo_a, hi_a) = (bounds_min[a] as f64, bounds_max[a] as f64);
        let (lo_b, hi_b) = (bounds_min[b] as f64, bounds_max[b] as f64);
        let mut chart = ChartBuilder::on(area)
            .caption(caption, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(40)
            .build_cartesian_2d(lo_a..hi_a, lo_b..hi_b)
            .map_err(|e| anyhow!("{e}"))?;
        chart.configure_mesh().draw().map_err(|e| anyhow!("{e}"))?;
        if let (Some(v), Some(t)) = (speed, trajectories.first()) {
            let lo = v.iter().copied().fold(f32::INFINITY, f32::min);
            let hi = v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            for (w, s) in t.windows(2).zip(v) {
                let f = ((s - lo) / (hi - lo).max(1e-6)) as f64;
                let c = HSLColor(0.66 * (1.0 - f), 0.9, 0.45);
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![
                            (w[0][a] as f64, w[0][b] as f64),
                            (w[1][a] as f64, w[1][b] as f64),
                        ],
                        c.stroke_width(3),
                    )))
                    .map_err(|e| anyhow!("{e}"))?;
            }
        }
        for (k, t) in trajectories.iter().enumerate() {
            if speed.is_some() {
                break;
            }
            let c = COLORS[k % COLORS.len()].mix(0.7);
            chart
                .draw_series(LineSeries::new(
                    t.iter().map(|p| (p[a] as f64, p[b] as f64)),
                    c.stroke_width(1),
                ))
                .map_err(|e| anyhow!("{e}"))?;
        }
        for (i, g) in gates.iter().enumerate() {
            // The frame's extent across the view: perpendicular to the axis
            // in the top view, vertical in the side view.
            let c = g.center;
            let outline: Vec<(f64, f64)> = if b == 1 {
                let (nx, ny) = (-g.axis[1], g.axis[0]);
                vec![
                    (
                        (c[0] - g.half_width * nx) as f64,
                        (c[1] - g.half_width * ny) as f64,
                    ),
                    (
                        (c[0] + g.half_width * nx) as f64,
                        (c[1] + g.half_width * ny) as f64,
                    ),
                ]
            } else {
                // Seen from the side an upright gate is a rectangle as wide
                // as its extent along x.
                let dx = (g.half_width * g.axis[1].abs()).max(0.05) as f64;
                let (x, z, hw) = (c[0] as f64, c[2] as f64, g.half_width as f64);
                vec![
                    (x - dx, z - hw),
                    (x + dx, z - hw),
                    (x + dx, z + hw),
                    (x - dx, z + hw),
                    (x - dx, z - hw),
                ]
            };
            let width = if b == 1 { 4 } else { 2 };
            chart
                .draw_series(std::iter::once(PathElement::new(
                    outline,
                    RGBColor(20, 50, 200).stroke_width(width),
                )))
                .map_err(|e| anyhow!("{e}"))?;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{i}"),
                    (c[a] as f64 + 0.3, c[b] as f64 + 0.3),
                    ("sans-serif", 16),
                )))
                .map_err(|e| anyhow!("{e}"))?;
        }
    }
    root.present()
        .map_err(|e| anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}

/// The gates of a track, for [`trajectories_png`].
pub fn track_gates(track: &race_env::Track) -> Vec<GateDraw> {
    track
        .gates
        .iter()
        .map(|g| GateDraw {
            center: g.position_m,
            axis: (g.pose().rotation * glam::Vec3::X).to_array(),
            half_width: 0.5 * g.opening_m + g.frame_width_m,
        })
        .collect()
}

/// Prints an evaluation report (markdown table and one line per failure)
/// and writes its trajectory figure to `png` and the report (without
/// trajectories) to `json`.
pub fn report_outputs(
    track: &race_env::Track,
    report: &mut race_env::EvalReport,
    png: &str,
    json: &str,
) -> Result<()> {
    println!(
        "{}\n{}",
        race_env::EvalReport::markdown_header(),
        report.markdown_row()
    );
    for f in &report.failures {
        println!(
            "  episode {}: {} (target gate {}, t = {:.2} s)",
            f.episode, f.reason, f.gate_index, f.time_s
        );
    }
    if let (Some(min), Some(mean)) = (
        report.min_gate_clearance_m,
        report.mean_min_gate_clearance_m,
    ) {
        println!(
            "closest gate pass: {:.2} m to spare (episodes' closest passes average {:.2} m)",
            min, mean
        );
    }
    let title = format!("{} on {}", report.policy, track.name);
    trajectories_png(
        png,
        &title,
        &track_gates(track),
        &report.trajectories,
        track.world_box.min_m,
        track.world_box.max_m,
    )?;
    report.trajectories.clear();
    crate::manifest::write_json(json, report)?;
    println!("wrote {json}, {png}");
    Ok(())
}

/// Writes `panels` as scatter plots (one dot per point, one colour per
/// series) in a grid of `cols` columns into a PNG of `width × height`.
pub fn scatter_grid(
    path: impl AsRef<std::path::Path>,
    panels: &[Panel],
    cols: usize,
    width: u32,
    height: u32,
) -> Result<()> {
    ensure_font()?;
    let path = path.as_ref();
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let cols = cols.max(1);
    let rows = panels.len().div_ceil(cols).max(1);
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let areas = root.split_evenly((rows, cols));
    for (panel, area) in panels.iter().zip(areas.iter()) {
        let ((x0, x1), (y0, y1)) = bounds(&panel.series);
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 15))
            .margin(6)
            .x_label_area_size(20)
            .y_label_area_size(30)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(panel.x_label.as_str())
            .y_desc(panel.y_label.as_str())
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        for (i, s) in panel.series.iter().enumerate() {
            let c = COLORS[i % COLORS.len()];
            chart
                .draw_series(
                    s.points
                        .iter()
                        .map(|&(x, y)| Circle::new((x, y), 2, c.mix(0.7).filled())),
                )
                .map_err(|e| anyhow!("{e}"))?
                .label(s.name.as_str())
                .legend(move |(x, y)| Circle::new((x + 8, y), 4, c.filled()));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
    }
    root.present()
        .map_err(|e| anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}

/// Writes a grouped bar chart: one group of bars per category, one bar
/// (and colour) per series in each group; `series[k].1[c]` is the height
/// of series `k` in category `c`.
pub fn bar_groups(
    path: impl AsRef<std::path::Path>,
    title: &str,
    y_label: &str,
    categories: &[String],
    series: &[(String, Vec<f64>)],
    width: u32,
    height: u32,
) -> Result<()> {
    ensure_font()?;
    let path = path.as_ref();
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let y_max = series
        .iter()
        .flat_map(|s| s.1.iter().copied())
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max)
        .max(1e-6)
        * 1.1;
    let y_min = series
        .iter()
        .flat_map(|s| s.1.iter().copied())
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::min);
    let n_cat = categories.len().max(1);
    let cats = categories.to_vec();
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..n_cat as f64, y_min..y_max)
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n_cat * 2 + 1)
        .x_label_formatter(&|x: &f64| {
            let f = x.fract();
            let i = x.floor() as usize;
            if (f - 0.5).abs() < 0.01 && i < cats.len() {
                cats[i].clone()
            } else {
                String::new()
            }
        })
        .y_desc(y_label)
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    let k = series.len().max(1) as f64;
    let w = 0.8 / k;
    for (si, (name, values)) in series.iter().enumerate() {
        let c = COLORS[si % COLORS.len()];
        chart
            .draw_series(
                values
                    .iter()
                    .enumerate()
                    .filter(|(_, v)| v.is_finite())
                    .map(|(ci, &v)| {
                        let x0 = ci as f64 + 0.1 + si as f64 * w;
                        Rectangle::new([(x0, 0.0), (x0 + w * 0.9, v)], c.filled())
                    }),
            )
            .map_err(|e| anyhow!("{e}"))?
            .label(name.as_str())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled()));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    root.present()
        .map_err(|e| anyhow!("writing {}: {e}", path.display()))?;
    Ok(())
}
