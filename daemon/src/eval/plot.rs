//! PNG plots shared by the evaluations: line plots (curves, optionally as steps or with
//! markers) and histograms. Rendered with `plotters` into memory, encoded as PNG and
//! written atomically.
//!
//! ```no_run
//! use oneshot::eval::plot::{LinePlot, Series, write_line_plot};
//! let plot = LinePlot {
//!     series: vec![Series::line("recall", vec![(0.0, 1.0), (1.0, 0.5)])],
//!     ..LinePlot::new("PR curve", "recall", "precision")
//! };
//! write_line_plot(std::path::Path::new("pr.png"), &plot).unwrap();
//! ```

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

/// The font family every plot uses (DejaVu Sans, shipped in `daemon/assets/fonts`).
pub const FONT: &str = "sans-serif";

static FONT_BYTES: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Errors drawing or writing a plot.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The embedded font could not be registered.
    #[error("cannot register the plot font")]
    Font,
    /// Drawing failed.
    #[error("cannot draw plot '{title}': {message}")]
    Draw {
        /// The plot's title.
        title: String,
        /// The backend's message.
        message: String,
    },
    /// PNG encoding failed.
    #[error("cannot encode plot '{title}' as PNG: {source}")]
    Encode {
        /// The plot's title.
        title: String,
        /// The encoder's error.
        source: image::ImageError,
    },
    /// Writing the file failed.
    #[error(transparent)]
    Output(#[from] crate::io::OutputError),
}

fn ensure_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok()
    });
    if ok { Ok(()) } else { Err(PlotError::Font) }
}

/// Colours of successive series.
pub const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// One curve of a line plot.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend text (no legend entry when empty).
    pub label: String,
    /// The points, in drawing order.
    pub points: Vec<(f64, f64)>,
    /// Draw as a step function: each y holds until the next x.
    pub step: bool,
    /// Draw a marker at every point.
    pub markers: bool,
}

impl Series {
    /// A plain polyline.
    pub fn line(label: &str, points: Vec<(f64, f64)>) -> Series {
        Series {
            label: label.to_string(),
            points,
            step: false,
            markers: false,
        }
    }

    /// The points a step function is drawn through.
    pub fn drawn_points(&self) -> Vec<(f64, f64)> {
        if !self.step {
            return self.points.clone();
        }
        let mut out = Vec::with_capacity(self.points.len() * 2);
        for (i, &(x, y)) in self.points.iter().enumerate() {
            if i > 0 {
                out.push((x, self.points[i - 1].1));
            }
            out.push((x, y));
        }
        out
    }
}

/// A line plot: axes, labels and curves.
#[derive(Debug, Clone, PartialEq)]
pub struct LinePlot {
    /// Caption above the plot.
    pub title: String,
    /// X axis label.
    pub x_label: String,
    /// Y axis label.
    pub y_label: String,
    /// X range; from the data when None.
    pub x_range: Option<(f64, f64)>,
    /// Y range; from the data when None.
    pub y_range: Option<(f64, f64)>,
    /// The curves.
    pub series: Vec<Series>,
    /// Image size in pixels.
    pub size: (u32, u32),
}

impl LinePlot {
    /// An empty 800×600 plot with automatic ranges.
    pub fn new(title: &str, x_label: &str, y_label: &str) -> LinePlot {
        LinePlot {
            title: title.to_string(),
            x_label: x_label.to_string(),
            y_label: y_label.to_string(),
            x_range: None,
            y_range: None,
            series: Vec::new(),
            size: (800, 600),
        }
    }
}

/// A histogram of values.
#[derive(Debug, Clone, PartialEq)]
pub struct Histogram {
    /// Caption above the plot.
    pub title: String,
    /// X axis label.
    pub x_label: String,
    /// Y axis label.
    pub y_label: String,
    /// The values.
    pub values: Vec<f64>,
    /// Number of bins (at least 1).
    pub bins: usize,
    /// Value range; from the data when None (starting at 0 for non-negative data).
    pub range: Option<(f64, f64)>,
    /// Image size in pixels.
    pub size: (u32, u32),
}

impl Histogram {
    /// An 800×600 histogram of `values` in `bins` bins over the data's range.
    pub fn new(title: &str, x_label: &str, values: Vec<f64>, bins: usize) -> Histogram {
        Histogram {
            title: title.to_string(),
            x_label: x_label.to_string(),
            y_label: "count".to_string(),
            values,
            bins,
            range: None,
            size: (800, 600),
        }
    }
}

/// One bin of a histogram: `[lo, hi)` (the last bin includes `hi`) and its count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bin {
    /// Lower edge.
    pub lo: f64,
    /// Upper edge.
    pub hi: f64,
    /// Values in the bin.
    pub count: usize,
}

/// A range that can be drawn: finite, with `lo < hi`.
fn usable_range(lo: f64, hi: f64, pad_frac: f64) -> (f64, f64) {
    if !lo.is_finite() || !hi.is_finite() || lo > hi {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        return (lo - 0.5, hi + 0.5);
    }
    let pad = (hi - lo) * pad_frac;
    (lo - pad, hi + pad)
}

fn data_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        })
}

/// Bins `values` (non-finite values and values outside the range are left out).
pub fn histogram_bins(values: &[f64], bins: usize, range: Option<(f64, f64)>) -> Vec<Bin> {
    let bins = bins.max(1);
    let (lo, hi) = match range {
        Some((lo, hi)) => usable_range(lo, hi, 0.0),
        None => {
            let (lo, hi) = data_range(values.iter().copied());
            let lo = if lo >= 0.0 { 0.0 } else { lo };
            usable_range(lo, hi, 0.0)
        }
    };
    let width = (hi - lo) / bins as f64;
    let mut out: Vec<Bin> = (0..bins)
        .map(|i| Bin {
            lo: lo + i as f64 * width,
            hi: if i + 1 == bins {
                hi
            } else {
                lo + (i + 1) as f64 * width
            },
            count: 0,
        })
        .collect();
    for &v in values {
        if !v.is_finite() || v < lo || v > hi {
            continue;
        }
        let i = (((v - lo) / width) as usize).min(bins - 1);
        out[i].count += 1;
    }
    out
}

fn draw_err<E: std::error::Error + Send + Sync>(
    title: &str,
) -> impl FnOnce(DrawingAreaErrorKind<E>) -> PlotError + '_ {
    move |e| PlotError::Draw {
        title: title.to_string(),
        message: e.to_string(),
    }
}

fn encode_png(title: &str, rgb: Vec<u8>, (w, h): (u32, u32)) -> Result<Vec<u8>, PlotError> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(&rgb, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|source| PlotError::Encode {
            title: title.to_string(),
            source,
        })?;
    Ok(out)
}

fn render<F>(title: &str, size: (u32, u32), draw: F) -> Result<Vec<u8>, PlotError>
where
    F: FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), PlotError>,
{
    ensure_font()?;
    let (w, h) = (size.0.max(64), size.1.max(64));
    let mut rgb = vec![0u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err(title))?;
        draw(&root)?;
        root.present().map_err(draw_err(title))?;
    }
    encode_png(title, rgb, (w, h))
}

/// Renders a line plot as PNG bytes.
pub fn render_line_plot(plot: &LinePlot) -> Result<Vec<u8>, PlotError> {
    let title = plot.title.as_str();
    let drawn: Vec<Vec<(f64, f64)>> = plot.series.iter().map(Series::drawn_points).collect();
    let (x0, x1) = plot.x_range.map_or_else(
        || usable_range_of(drawn.iter().flatten().map(|p| p.0)),
        |(a, b)| usable_range(a, b, 0.0),
    );
    let (y0, y1) = plot.y_range.map_or_else(
        || usable_range_of(drawn.iter().flatten().map(|p| p.1)),
        |(a, b)| usable_range(a, b, 0.0),
    );
    render(title, plot.size, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT, 24))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(64)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(draw_err(title))?;
        chart
            .configure_mesh()
            .x_desc(plot.x_label.as_str())
            .y_desc(plot.y_label.as_str())
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()
            .map_err(draw_err(title))?;
        let mut any_label = false;
        for (i, (s, pts)) in plot.series.iter().zip(&drawn).enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let line = chart
                .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))
                .map_err(draw_err(title))?;
            if !s.label.is_empty() {
                any_label = true;
                line.label(s.label.as_str()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(2))
                });
            }
            if s.markers {
                chart
                    .draw_series(s.points.iter().map(|&p| Circle::new(p, 3, color.filled())))
                    .map_err(draw_err(title))?;
            }
        }
        if any_label {
            chart
                .configure_series_labels()
                .label_font((FONT, 15))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(draw_err(title))?;
        }
        Ok(())
    })
}

fn usable_range_of(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = data_range(values);
    usable_range(lo, hi, 0.05)
}

/// Renders a histogram as PNG bytes.
pub fn render_histogram(hist: &Histogram) -> Result<Vec<u8>, PlotError> {
    let title = hist.title.as_str();
    let bins = histogram_bins(&hist.values, hist.bins, hist.range);
    let (x0, x1) = match (bins.first(), bins.last()) {
        (Some(a), Some(b)) => (a.lo, b.hi),
        _ => (0.0, 1.0),
    };
    let top = bins.iter().map(|b| b.count).max().unwrap_or(0).max(1) as f64 * 1.1;
    render(title, hist.size, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT, 24))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(64)
            .build_cartesian_2d(x0..x1, 0.0..top)
            .map_err(draw_err(title))?;
        chart
            .configure_mesh()
            .x_desc(hist.x_label.as_str())
            .y_desc(hist.y_label.as_str())
            .y_label_formatter(&|v: &f64| {
                // Counts are whole numbers: label only the whole ticks.
                if (v - v.round()).abs() < 1e-9 {
                    format!("{v:.0}")
                } else {
                    String::new()
                }
            })
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()
            .map_err(draw_err(title))?;
        let color = PALETTE[0];
        chart
            .draw_series(bins.iter().filter(|b| b.count > 0).map(|b| {
                Rectangle::new(
                    [(b.lo, 0.0), (b.hi, b.count as f64)],
                    color.mix(0.75).filled(),
                )
            }))
            .map_err(draw_err(title))?;
        chart
            .draw_series(bins.iter().filter(|b| b.count > 0).map(|b| {
                Rectangle::new([(b.lo, 0.0), (b.hi, b.count as f64)], BLACK.stroke_width(1))
            }))
            .map_err(draw_err(title))?;
        Ok(())
    })
}

/// Renders a line plot and writes it atomically to `path`.
pub fn write_line_plot(path: &Path, plot: &LinePlot) -> Result<(), PlotError> {
    let png = render_line_plot(plot)?;
    crate::io::write_atomic(path, &png)?;
    Ok(())
}

/// Renders a histogram and writes it atomically to `path`.
pub fn write_histogram(path: &Path, hist: &Histogram) -> Result<(), PlotError> {
    let png = render_histogram(hist)?;
    crate::io::write_atomic(path, &png)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(png: &[u8]) -> image::RgbImage {
        image::load_from_memory_with_format(png, image::ImageFormat::Png)
            .expect("valid png")
            .to_rgb8()
    }

    fn count_color(img: &image::RgbImage, c: RGBColor) -> usize {
        img.pixels().filter(|p| p.0 == [c.0, c.1, c.2]).count()
    }

    #[test]
    fn bins_of_known_values() {
        let b = histogram_bins(
            &[0.0, 0.1, 0.5, 0.99, 1.0, f64::NAN, 2.0],
            2,
            Some((0.0, 1.0)),
        );
        assert_eq!(b.len(), 2);
        assert_eq!((b[0].lo, b[0].hi, b[0].count), (0.0, 0.5, 2));
        // 0.5, 0.99 and the upper edge 1.0 land in the last bin; NaN and 2.0 are left out.
        assert_eq!((b[1].lo, b[1].hi, b[1].count), (0.5, 1.0, 3));
        // Automatic range starts at 0 for non-negative data.
        let b = histogram_bins(&[1.0, 3.0], 3, None);
        assert_eq!(b[0].lo, 0.0);
        assert_eq!(b[2].hi, 3.0);
        assert_eq!(b.iter().map(|b| b.count).collect::<Vec<_>>(), vec![0, 1, 1]);
        // Degenerate and empty data still give a drawable range.
        assert_eq!(histogram_bins(&[], 4, None).len(), 4);
        let b = histogram_bins(&[-2.0, -2.0], 1, None);
        assert_eq!(b[0].count, 2);
        assert!(b[0].lo < -2.0 && b[0].hi > -2.0);
    }

    #[test]
    fn step_points() {
        let s = Series {
            step: true,
            ..Series::line("", vec![(0.0, 1.0), (1.0, 0.5), (3.0, 0.0)])
        };
        assert_eq!(
            s.drawn_points(),
            vec![(0.0, 1.0), (1.0, 1.0), (1.0, 0.5), (3.0, 0.5), (3.0, 0.0)]
        );
    }

    #[test]
    fn line_plot_draws_its_curves() {
        let plot = LinePlot {
            series: vec![
                Series::line("a", vec![(0.0, 0.0), (1.0, 1.0)]),
                Series {
                    markers: true,
                    ..Series::line("b", vec![(0.0, 1.0), (1.0, 0.0)])
                },
            ],
            size: (400, 300),
            ..LinePlot::new("test", "x", "y")
        };
        let img = decode(&render_line_plot(&plot).expect("render"));
        assert_eq!(img.dimensions(), (400, 300));
        // Both series colours appear; most of the image is white background.
        assert!(count_color(&img, PALETTE[0]) > 100);
        assert!(count_color(&img, PALETTE[1]) > 100);
        assert!(count_color(&img, WHITE) > 400 * 300 / 2);
        // Text was rendered with the font: dark pixels outside the plotted colours.
        let dark = img.pixels().filter(|p| p.0.iter().all(|&c| c < 80)).count();
        assert!(dark > 200, "{dark}");
    }

    #[test]
    fn empty_plots_render() {
        let img = decode(&render_line_plot(&LinePlot::new("empty", "x", "y")).expect("line"));
        assert_eq!(img.dimensions(), (800, 600));
        let h = Histogram::new("empty", "x", vec![], 10);
        let img = decode(&render_histogram(&h).expect("hist"));
        assert_eq!(img.dimensions(), (800, 600));
    }

    #[test]
    fn histogram_bars_are_drawn_and_file_written() {
        let dir = tempfile::tempdir().expect("tmp");
        let f = dir.path().join("sub/h.png");
        let h = Histogram::new("errors", "m", vec![0.1, 0.2, 0.2, 0.3, 0.9], 9);
        write_histogram(&f, &h).expect("write");
        let img = decode(&std::fs::read(&f).expect("read"));
        // Bars are a blend of the palette colour with white: look for bluish pixels.
        let bluish = img
            .pixels()
            .filter(|p| p.0[2] > 150 && p.0[0] < 150 && p.0[1] < 200)
            .count();
        assert!(bluish > 1000, "{bluish}");
    }
}
