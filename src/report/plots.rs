//! Line plots with confidence bands, written as PNG and SVG with plotters. PNG text is drawn
//! with the embedded DejaVu Sans (`assets/fonts/`, its licence beside it) through plotters'
//! `ab_glyph` support, so labels look the same on any machine and need no installed font.
//! Series are grouped (learned variants, baselines, external estimators): each group has its
//! own line style (solid, dashed, dotted), each series a colour-blind-safe colour (Okabe-Ito)
//! and a marker shape, and the legend sits outside the data, right of the plot, group by group.
//! The report builds [`LinePlot`]s from the study's numbers; this module only draws what it is
//! given and never computes a statistic.

use std::path::Path;

use anyhow::{anyhow, Context};
use plotters::coord::Shift;
use plotters::prelude::*;

/// PNG and SVG size in pixels (the legend panel is the right [`LEGEND_WIDTH`] of it).
pub const PLOT_SIZE: (u32, u32) = (960, 520);
/// Width of the legend panel, pixels.
const LEGEND_WIDTH: u32 = 210;

/// The embedded font of every PNG label.
static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Registers [`FONT`] as plotters' `sans-serif` (once per process).
fn register_font() -> anyhow::Result<()> {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(anyhow!("the embedded plot font could not be read"))
    }
}

/// Which kind of estimator a series is: it sets the line style and the legend group.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default)]
pub enum SeriesGroup {
    /// bico's learned variants (and anything that is not a comparison): solid lines.
    #[default]
    Learned,
    /// Training-free and random baselines: dashed lines.
    Baseline,
    /// Estimators run outside bico: dotted lines.
    External,
}

impl SeriesGroup {
    fn title(self) -> &'static str {
        match self {
            SeriesGroup::Learned => "learned",
            SeriesGroup::Baseline => "baselines",
            SeriesGroup::External => "external",
        }
    }
}

/// One line, optionally with a band.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend name.
    pub name: String,
    /// Points `(x, y)` in axis units, in x order.
    pub points: Vec<(f64, f64)>,
    /// Band `(x, lo, hi)`, empty for none.
    pub band: Vec<(f64, f64, f64)>,
    /// Points marked with a cross in the series' colour (the breakdown point), empty for none.
    pub marks: Vec<(f64, f64)>,
    /// The legend group and line style.
    pub group: SeriesGroup,
}

/// A plot: axes, title and series.
#[derive(Debug, Clone, PartialEq)]
pub struct LinePlot {
    /// Title on top.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// x range.
    pub x_range: (f64, f64),
    /// y range.
    pub y_range: (f64, f64),
    /// The lines.
    pub series: Vec<Series>,
    /// Kept for the callers' layout wishes; the legend is always outside, right of the data.
    pub legend_right: bool,
    /// A logarithmic x axis (x values and range must be positive; ticks at powers of ten
    /// and their 2 and 5 multiples).
    pub log_x: bool,
}

fn tick(v: &f64) -> String {
    let s = format!("{:.2}", v);
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

/// Okabe-Ito's colour-blind-safe colours (black last), then the plotters palette.
fn colour(i: usize) -> RGBColor {
    const OKABE_ITO: [(u8, u8, u8); 8] = [
        (0, 114, 178),
        (213, 94, 0),
        (0, 158, 115),
        (204, 121, 167),
        (230, 159, 0),
        (86, 180, 233),
        (120, 120, 120),
        (0, 0, 0),
    ];
    if let Some(&(r, g, b)) = OKABE_ITO.get(i) {
        RGBColor(r, g, b)
    } else {
        let c = Palette99::pick(i).to_rgba();
        RGBColor(c.0, c.1, c.2)
    }
}

/// Marker shapes, cycled per series.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Marker {
    Circle,
    Triangle,
    Square,
    Cross,
    Diamond,
}

const MARKERS: [Marker; 5] = [
    Marker::Circle,
    Marker::Triangle,
    Marker::Square,
    Marker::Cross,
    Marker::Diamond,
];

/// The style of series `i` of a plot (in drawing order): colour, marker, group.
#[derive(Debug, Clone, Copy)]
struct Style {
    colour: RGBColor,
    marker: Marker,
    group: SeriesGroup,
}

/// Dark, saturated colours of the baselines (dashed), distinct from Okabe-Ito's and readable
/// on white: dark grey, brown, dark teal, dark violet, olive, dark red.
const BASELINE_COLOURS: [(u8, u8, u8); 6] = [
    (80, 80, 80),
    (140, 81, 10),
    (1, 102, 94),
    (84, 39, 143),
    (128, 128, 0),
    (165, 0, 38),
];

/// Styles of `series`: the learned variants take Okabe-Ito's colours in order, the baselines
/// the dark set above, external estimators Okabe-Ito's again from the end (their dotted line
/// tells them apart); markers cycle over every series, so no two series share colour, marker
/// and line style.
fn styles(series: &[Series]) -> Vec<Style> {
    let mut per_group = [0usize; 3];
    series
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let g = s.group as usize;
            let j = per_group[g];
            per_group[g] += 1;
            let colour = match s.group {
                SeriesGroup::Learned => colour(j),
                SeriesGroup::Baseline => BASELINE_COLOURS
                    .get(j)
                    .map_or_else(|| colour(8 + j), |&(r, g, b)| RGBColor(r, g, b)),
                SeriesGroup::External => colour(7usize.saturating_sub(j % 8)),
            };
            Style {
                colour,
                marker: MARKERS[k % MARKERS.len()],
                group: s.group,
            }
        })
        .collect()
}

fn widen(r: (f64, f64)) -> (f64, f64) {
    if (r.1 - r.0).abs() < 1e-12 || !r.0.is_finite() || !r.1.is_finite() {
        let c = if r.0.is_finite() { r.0 } else { 0.0 };
        (c - 0.5, c + 0.5)
    } else {
        r
    }
}

/// Draws `marker` at pixel `p` of a plain area (the legend).
fn legend_marker<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: (i32, i32),
    marker: Marker,
    c: RGBColor,
    r: i32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let fill = c.filled();
    match marker {
        Marker::Circle => area.draw(&Circle::new(p, r, fill)),
        Marker::Triangle => area.draw(&TriangleMarker::new(p, r + 1, fill)),
        Marker::Square => area.draw(&Rectangle::new(
            [(p.0 - r, p.1 - r), (p.0 + r, p.1 + r)],
            fill,
        )),
        Marker::Cross => area.draw(&Cross::new(p, r, c.stroke_width(2))),
        Marker::Diamond => {
            let q = r + 1;
            area.draw(&Polygon::new(
                vec![
                    (p.0, p.1 - q),
                    (p.0 + q, p.1),
                    (p.0, p.1 + q),
                    (p.0 - q, p.1),
                ],
                fill,
            ))
        }
    }
}

/// Draws `marker` at each of `pts` (chart coordinates).
macro_rules! draw_markers {
    ($target:expr, $pts:expr, $marker:expr, $c:expr, $r:expr) => {{
        let (c, r): (RGBColor, i32) = ($c, $r);
        let fill = c.filled();
        match $marker {
            Marker::Circle => $target.draw_series($pts.map(|p| Circle::new(p, r, fill))),
            Marker::Triangle => {
                $target.draw_series($pts.map(|p| TriangleMarker::new(p, r + 1, fill)))
            }
            Marker::Square => $target.draw_series(
                $pts.map(|p| EmptyElement::at(p) + Rectangle::new([(-r, -r), (r, r)], fill)),
            ),
            Marker::Cross => $target.draw_series($pts.map(|p| Cross::new(p, r, c.stroke_width(2)))),
            Marker::Diamond => $target.draw_series($pts.map(|p| {
                let q = r + 1;
                EmptyElement::at(p) + Polygon::new(vec![(0, -q), (q, 0), (0, q), (-q, 0)], fill)
            })),
        }
    }};
}

/// Dash and gap lengths (pixels) of a group's lines; `None` for solid.
fn dashes(g: SeriesGroup) -> Option<(u32, u32)> {
    match g {
        SeriesGroup::Learned => None,
        SeriesGroup::Baseline => Some((9, 5)),
        SeriesGroup::External => Some((2, 4)),
    }
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, plot: &LinePlot) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing plot {:?}: {e}", plot.title);
    root.fill(&WHITE).map_err(e)?;
    if plot.log_x {
        return draw_log_x(root, plot);
    }
    let (w, _) = root.dim_in_pixel();
    let (area, legend) = root.split_horizontally(w.saturating_sub(LEGEND_WIDTH));
    let x = widen(plot.x_range);
    let y = widen(plot.y_range);
    let mut chart = ChartBuilder::on(&area)
        .caption(&plot.title, ("sans-serif", 17))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(60)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(plot.x_label.as_str())
        .y_desc(plot.y_label.as_str())
        .label_style(("sans-serif", 13))
        .x_label_formatter(&x_tick)
        .y_label_formatter(&tick)
        .axis_desc_style(("sans-serif", 15))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(e)?;
    let sty = styles(&plot.series);
    for (s, st) in plot.series.iter().zip(&sty) {
        let c = st.colour;
        if s.band.len() >= 2 {
            let poly: Vec<(f64, f64)> = s
                .band
                .iter()
                .map(|&(x, lo, _)| (x, lo))
                .chain(s.band.iter().rev().map(|&(x, _, hi)| (x, hi)))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.12).filled())))
                .map_err(e)?;
        } else if let Some(&(x, lo, hi)) = s.band.first() {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(x, lo), (x, hi)],
                    c.mix(0.5).stroke_width(3),
                )))
                .map_err(e)?;
        }
        let pts = s.points.iter().copied();
        match dashes(st.group) {
            None => chart
                .draw_series(LineSeries::new(pts, c.stroke_width(2)))
                .map_err(e)?,
            Some((dash, gap)) => chart
                .draw_series(DashedLineSeries::new(pts, dash, gap, c.stroke_width(2)))
                .map_err(e)?,
        };
        draw_markers!(chart, s.points.iter().copied(), st.marker, c, 4).map_err(e)?;
        // A breakdown mark: a cross inside a ring, larger than the level markers.
        chart
            .draw_series(s.marks.iter().map(|&p| Cross::new(p, 7, c.stroke_width(2))))
            .map_err(e)?;
        chart
            .draw_series(
                s.marks
                    .iter()
                    .map(|&p| Circle::new(p, 10, c.stroke_width(1))),
            )
            .map_err(e)?;
    }
    draw_legend(&legend, &plot.series, &sty).map_err(e)?;
    root.present().map_err(e)?;
    Ok(())
}

/// The legend panel: a heading per group, then each series' line sample, marker and name.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    series: &[Series],
    sty: &[Style],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let font = ("sans-serif", 13).into_font();
    let head = ("sans-serif", 13).into_font().color(&RGBColor(90, 90, 90));
    let mut y = 48i32;
    let mut group = None;
    let mut order: Vec<usize> = (0..series.len()).collect();
    order.sort_by_key(|&i| (sty[i].group, i));
    for i in order {
        let (s, st) = (&series[i], sty[i]);
        if group != Some(st.group) {
            if group.is_some() {
                y += 6;
            }
            area.draw(&Text::new(st.group.title(), (8, y - 7), head.clone()))?;
            y += 18;
            group = Some(st.group);
        }
        let c = st.colour;
        match dashes(st.group) {
            None => area.draw(&PathElement::new(vec![(10, y), (42, y)], c.stroke_width(2)))?,
            Some((dash, gap)) => {
                let mut x0 = 10;
                while x0 < 42 {
                    let x1 = (x0 + dash as i32).min(42);
                    area.draw(&PathElement::new(vec![(x0, y), (x1, y)], c.stroke_width(2)))?;
                    x0 = x1 + gap as i32;
                }
            }
        }
        legend_marker(area, (26, y), st.marker, c, 4)?;
        let name: String = if s.name.chars().count() > 22 {
            s.name
                .chars()
                .take(21)
                .chain(std::iter::once('…'))
                .collect()
        } else {
            s.name.clone()
        };
        area.draw(&Text::new(name, (50, y - 7), font.clone()))?;
        y += 20;
    }
    Ok(())
}
/// [`draw`] with a logarithmic x axis: the same plot in log10(x), with ticks labelled by x.
fn draw_log_x<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    plot: &LinePlot,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let lg = |v: f64| v.max(1e-12).log10();
    let mut p = plot.clone();
    p.log_x = false;
    p.x_range = (
        lg(plot.x_range.0),
        lg(plot.x_range.1.max(plot.x_range.0 * 1.0001)),
    );
    for s in &mut p.series {
        s.points.retain(|q| q.0 > 0.0);
        s.points.iter_mut().for_each(|q| q.0 = lg(q.0));
        s.band.retain(|q| q.0 > 0.0);
        s.band.iter_mut().for_each(|q| q.0 = lg(q.0));
        s.marks.retain(|q| q.0 > 0.0);
        s.marks.iter_mut().for_each(|q| q.0 = lg(q.0));
    }
    p.x_label = format!("{} (log scale)", plot.x_label);
    LOG_TICKS.with(|t| t.set(true));
    let r = draw(root, &p);
    LOG_TICKS.with(|t| t.set(false));
    r
}

thread_local! {
    /// While set, x tick labels are 10^v (drawing a log-x plot).
    static LOG_TICKS: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

fn x_tick(v: &f64) -> String {
    if LOG_TICKS.with(|t| t.get()) {
        let x = 10f64.powf(*v);
        if x >= 100.0 {
            format!("{:.0}", x)
        } else {
            tick(&((x * 100.0).round() / 100.0))
        }
    } else {
        tick(v)
    }
}

/// Renders `plot` to PNG bytes.
pub fn render_png(plot: &LinePlot) -> anyhow::Result<Vec<u8>> {
    let (w, h) = PLOT_SIZE;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        register_font()?;
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        draw(&root, plot)?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| anyhow!("plot buffer size"))?;
    // Best compression with adaptive filters: anti-aliased text and bands make the default
    // encoding about twice as large, and a study writes a hundred plots.
    let mut out = Vec::new();
    let enc = image::codecs::png::PngEncoder::new_with_quality(
        &mut out,
        image::codecs::png::CompressionType::Best,
        image::codecs::png::FilterType::Adaptive,
    );
    img.write_with_encoder(enc).context("encoding plot PNG")?;
    Ok(out)
}

/// Renders `plot` to an SVG document.
pub fn render_svg(plot: &LinePlot) -> anyhow::Result<String> {
    let mut s = String::new();
    {
        register_font()?;
        let root = SVGBackend::with_string(&mut s, PLOT_SIZE).into_drawing_area();
        draw(&root, plot)?;
    }
    Ok(s)
}

/// Writes `stem.png` and `stem.svg` (atomically) in `dir`.
pub fn write_plot(plot: &LinePlot, dir: &Path, stem: &str) -> anyhow::Result<()> {
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    bico_dataset::io::write_atomic(&png, &render_png(plot)?)
        .with_context(|| format!("writing {}", png.display()))?;
    bico_dataset::io::write_atomic(&svg, render_svg(plot)?.as_bytes())
        .with_context(|| format!("writing {}", svg.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_plot() -> LinePlot {
        let xs = [0.0, 10.0, 20.0, 30.0];
        LinePlot {
            title: "ADD-S AUC vs occlusion".into(),
            x_label: "occlusion (%)".into(),
            y_label: "ADD-S AUC (%)".into(),
            x_range: (0.0, 30.0),
            y_range: (0.0, 100.0),
            series: (0..3)
                .map(|k| Series {
                    name: format!("variant {k}"),
                    points: xs.iter().map(|&x| (x, 90.0 - x * (k + 1) as f64)).collect(),
                    band: xs
                        .iter()
                        .map(|&x| (x, 85.0 - x * (k + 1) as f64, 95.0 - x * (k + 1) as f64))
                        .collect(),
                    marks: vec![(20.0, 45.0)],
                    group: if k == 2 {
                        SeriesGroup::Baseline
                    } else {
                        SeriesGroup::Learned
                    },
                })
                .collect(),
            legend_right: false,
            log_x: false,
        }
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick(&100.0), "100");
        assert_eq!(tick(&0.5), "0.5");
        assert_eq!(tick(&-0.0001), "0");
        assert_eq!(tick(&2.25), "2.25");
    }

    #[test]
    fn png_decodes_to_the_plot_size_and_is_not_blank() {
        let bytes = render_png(&sample_plot()).unwrap();
        let img = image::load_from_memory(&bytes).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), PLOT_SIZE);
        let non_white = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        assert!(non_white > 2000, "{non_white}");
        // The first series' colour appears (the line was drawn).
        assert!(img.pixels().any(|p| p.0 == [0, 114, 178]));
    }

    #[test]
    fn svg_holds_the_title_and_every_legend_name() {
        let svg = render_svg(&sample_plot()).unwrap();
        assert!(svg.starts_with("<svg"));
        for s in ["ADD-S AUC vs occlusion", "variant 0", "variant 2"] {
            assert!(svg.contains(s), "{s}");
        }
    }

    #[test]
    fn legend_groups_series_outside_the_data() {
        let svg = render_svg(&sample_plot()).unwrap();
        // Headings of the two groups present, none of the absent one.
        // (plotters writes a text's content on its own line.)
        assert!(
            svg.contains(">\nlearned\n<") && svg.contains(">\nbaselines\n<"),
            "{svg}"
        );
        assert!(!svg.contains(">\nexternal\n<"));
        // Every legend entry sits in the right-hand panel, beyond the plotting area.
        let panel = (PLOT_SIZE.0 - LEGEND_WIDTH) as f64;
        for name in ["variant 0", "variant 1", "variant 2"] {
            let at = svg.find(&format!(">\n{name}\n<")).unwrap();
            let tag = &svg[svg[..at].rfind("<text").unwrap()..at];
            let x: f64 = tag
                .split("x=\"")
                .nth(1)
                .and_then(|r| r.split('"').next())
                .and_then(|v| v.parse().ok())
                .unwrap_or_else(|| panic!("no x in {tag}"));
            assert!(x >= panel, "{name} at x {x}");
        }
        // The baseline is dashed, in the first baseline colour: it appears in pieces.
        assert!(svg.matches("stroke=\"#505050\"").count() > 3);
    }

    #[test]
    fn styles_differ_between_series() {
        let p = sample_plot();
        let st = styles(&p.series);
        for i in 0..st.len() {
            for j in 0..i {
                assert!(st[i].colour != st[j].colour || st[i].marker != st[j].marker);
            }
        }
        assert_eq!(st[2].group, SeriesGroup::Baseline);
        assert_eq!(dashes(SeriesGroup::Learned), None);
        assert!(dashes(SeriesGroup::Baseline).is_some());
    }

    #[test]
    fn degenerate_ranges_and_single_points_still_draw() {
        let plot = LinePlot {
            title: "one".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            x_range: (1.0, 1.0),
            y_range: (50.0, 50.0),
            series: vec![Series {
                name: "a".into(),
                points: vec![(1.0, 50.0)],
                band: vec![(1.0, 40.0, 60.0)],
                marks: vec![(1.0, 25.0)],
                group: SeriesGroup::External,
            }],
            legend_right: true,
            log_x: false,
        };
        let dir = tempfile::tempdir().unwrap();
        write_plot(&plot, dir.path(), "p").unwrap();
        assert!(image::open(dir.path().join("p.png")).is_ok());
        assert!(std::fs::read_to_string(dir.path().join("p.svg"))
            .unwrap()
            .contains("</svg>"));
    }
}
