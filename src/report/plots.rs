//! Line plots with confidence bands, written as PNG (built-in font, see [`super::font`]) and SVG
//! with plotters. The report builds [`LinePlot`]s from the study's numbers; this module only
//! draws what it is given and never computes a statistic.

use std::path::Path;

use anyhow::{anyhow, Context};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::font::LabelledBitmap;

/// PNG and SVG size in pixels.
pub const PLOT_SIZE: (u32, u32) = (800, 500);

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
    /// Legend in the lower right corner instead of the lower left.
    pub legend_right: bool,
    /// A logarithmic x axis (x values and range must be positive; ticks at powers of ten
    /// and their 2 and 5 multiples).
    pub log_x: bool,
}

/// A tick label: at most two decimals, trailing zeros dropped.
fn tick(v: &f64) -> String {
    let s = format!("{v:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

fn colour(i: usize) -> RGBColor {
    // Fixed, distinguishable colours (Okabe-Ito), then the plotters palette.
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

fn widen(r: (f64, f64)) -> (f64, f64) {
    if (r.1 - r.0).abs() < 1e-12 || !r.0.is_finite() || !r.1.is_finite() {
        let c = if r.0.is_finite() { r.0 } else { 0.0 };
        (c - 0.5, c + 0.5)
    } else {
        r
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
    let x = widen(plot.x_range);
    let y = widen(plot.y_range);
    let mut chart = ChartBuilder::on(root)
        .caption(&plot.title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(plot.x_label.as_str())
        .y_desc(plot.y_label.as_str())
        .label_style(("sans-serif", 12))
        .x_label_formatter(&x_tick)
        .y_label_formatter(&tick)
        .axis_desc_style(("sans-serif", 16))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(e)?;
    for (i, s) in plot.series.iter().enumerate() {
        let c = colour(i);
        if s.band.len() >= 2 {
            let poly: Vec<(f64, f64)> = s
                .band
                .iter()
                .map(|&(x, lo, _)| (x, lo))
                .chain(s.band.iter().rev().map(|&(x, _, hi)| (x, hi)))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.15).filled())))
                .map_err(e)?;
        } else if let Some(&(x, lo, hi)) = s.band.first() {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(x, lo), (x, hi)],
                    c.mix(0.5).stroke_width(3),
                )))
                .map_err(e)?;
        }
        chart
            .draw_series(LineSeries::new(s.points.iter().copied(), c.stroke_width(2)))
            .map_err(e)?
            .label(s.name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
        chart
            .draw_series(s.points.iter().map(|&p| Circle::new(p, 3, c.filled())))
            .map_err(e)?;
        // A mark: a cross inside a ring, larger than the level points.
        chart
            .draw_series(s.marks.iter().map(|&p| Cross::new(p, 6, c.stroke_width(2))))
            .map_err(e)?;
        chart
            .draw_series(
                s.marks
                    .iter()
                    .map(|&p| Circle::new(p, 8, c.stroke_width(1))),
            )
            .map_err(e)?;
    }
    if !plot.series.is_empty() {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(180, 180, 180))
            .label_font(("sans-serif", 12))
            .position(if plot.legend_right {
                SeriesLabelPosition::LowerRight
            } else {
                SeriesLabelPosition::LowerLeft
            })
            .draw()
            .map_err(e)?;
    }
    root.present().map_err(e)?;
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
        let root = LabelledBitmap::with_buffer(&mut buf, (w, h)).into_drawing_area();
        draw(&root, plot)?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| anyhow!("plot buffer size"))?;
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .context("encoding plot PNG")?;
    Ok(out.into_inner())
}

/// Renders `plot` to an SVG document.
pub fn render_svg(plot: &LinePlot) -> anyhow::Result<String> {
    let mut s = String::new();
    {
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
