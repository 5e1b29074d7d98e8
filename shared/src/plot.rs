//! PNG figures of tap clips: waveforms and onset-strength envelopes, one clip or several
//! overlaid (a reference and a generated tap, as in the paper's Figs 4 and 5).
//!
//! - [`ClipTrace`]: one clip to draw (its samples and [`ClipFeatures`]) with a legend label.
//! - [`Panel`]: what a panel shows, [`Panel::Waveform`] or [`Panel::OnsetEnvelope`].
//! - [`draw_figure`]: a PNG with the given panels stacked, every trace overlaid in each, librosa
//!   onsets as thin vertical lines and beats as wide translucent bands, in the trace's colour.
//! - [`PlotError`]: a figure that could not be drawn (any plotters error converts into it).
//! - [`PALETTE`] and the fonts ([`AXIS_LABEL_FONT`], [`AXIS_DESC_FONT`], [`LEGEND_FONT`]) are
//!   public so that other figures (the learner's learning curve) look the same.

use std::path::Path;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use thiserror::Error;

use crate::features::ClipFeatures;
use crate::features::frame::frame_time_s;

/// Width of a figure (pixels).
const WIDTH_PX: u32 = 1200;
/// Height of one panel (pixels).
const PANEL_HEIGHT_PX: u32 = 420;
/// Waveform columns drawn (about one per pixel): each is a vertical min-to-max segment.
const WAVEFORM_COLUMNS: usize = 1200;
/// Font of the tick labels (family, size in pixels).
pub const AXIS_LABEL_FONT: (&str, u32) = ("sans-serif", 15);
/// Font of the axis descriptions (family, size in pixels).
pub const AXIS_DESC_FONT: (&str, u32) = ("sans-serif", 17);
/// Font of the legend entries (family, size in pixels).
pub const LEGEND_FONT: (&str, u32) = ("sans-serif", 15);
/// Trace colours, in order (matplotlib's first four: blue, orange, green, red).
pub const PALETTE: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
];

/// A figure that could not be drawn.
#[derive(Debug, Error)]
pub enum PlotError {
    /// There was nothing to draw (no trace or no panel).
    #[error("nothing to plot: a figure needs at least one clip and one panel")]
    Nothing,
    /// plotters failed (font, file or drawing error).
    #[error("drawing failed: {0}")]
    Draw(String),
}

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for PlotError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        Self::Draw(e.to_string())
    }
}

/// One clip to draw.
#[derive(Debug, Clone, Copy)]
pub struct ClipTrace<'a> {
    /// Legend label, e.g. the file name or "reference".
    pub label: &'a str,
    /// The clip's samples (full scale 1), at `features.sample_rate_hz`.
    pub samples: &'a [f32],
    /// The clip's features (envelope, onsets, beats).
    pub features: &'a ClipFeatures,
}

impl ClipTrace<'_> {
    fn duration_s(&self) -> f64 {
        self.features.duration_s()
    }
}

/// What one panel of a figure shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Panel {
    /// Amplitude (full scale) against time (s).
    Waveform,
    /// librosa's onset strength (mean dB rise per mel band) against time (s).
    OnsetEnvelope,
}

/// Draws `panels` stacked top to bottom into the PNG `path`, each overlaying every trace.
pub fn draw_figure(
    path: &Path,
    title: &str,
    panels: &[Panel],
    traces: &[ClipTrace<'_>],
) -> Result<(), PlotError> {
    if panels.is_empty() || traces.is_empty() {
        return Err(PlotError::Nothing);
    }
    let height_px = PANEL_HEIGHT_PX * panels.len() as u32 + 40;
    let root = BitMapBackend::new(path, (WIDTH_PX, height_px)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 24))?;
    for (area, panel) in root.split_evenly((panels.len(), 1)).iter().zip(panels) {
        match panel {
            Panel::Waveform => draw_waveform_panel(area, traces)?,
            Panel::OnsetEnvelope => draw_envelope_panel(area, traces)?,
        }
    }
    Ok(root.present()?)
}

/// Draws the waveforms of `traces` as min/max bands, with onset and beat markers.
pub fn draw_waveform_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    traces: &[ClipTrace<'_>],
) -> Result<(), PlotError>
where
    DB::ErrorType: 'static,
{
    let peak = traces
        .iter()
        .flat_map(|t| t.samples.iter())
        .fold(0.0_f32, |m, s| m.max(s.abs()));
    let y_max = f64::from(peak.max(1e-4)) * 1.05;
    let mut chart = ChartBuilder::on(area)
        .caption("waveform", ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(52)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..max_duration_s(traces), -y_max..y_max)?;
    chart
        .configure_mesh()
        .light_line_style(WHITE)
        .x_desc("time (s)")
        .y_desc("amplitude (full scale = 1)")
        .label_style(AXIS_LABEL_FONT)
        .axis_desc_style(AXIS_DESC_FONT)
        .draw()?;
    for (trace, &colour) in traces.iter().zip(PALETTE.iter().cycle()) {
        draw_markers(&mut chart, trace, colour, (-y_max, y_max))?;
        let columns = min_max_columns(
            trace.samples,
            trace.features.sample_rate_hz,
            WAVEFORM_COLUMNS,
        );
        let style = colour.mix(0.6).stroke_width(1);
        chart
            .draw_series(
                columns
                    .into_iter()
                    .map(|(t, low, high)| PathElement::new(vec![(t, low), (t, high)], style)),
            )?
            .label(trace.label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 16, y + 5)], colour.filled()));
    }
    draw_legend(&mut chart)
}

/// Draws the onset-strength envelopes of `traces` as lines, with onset and beat markers.
pub fn draw_envelope_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    traces: &[ClipTrace<'_>],
) -> Result<(), PlotError>
where
    DB::ErrorType: 'static,
{
    let env_max = traces
        .iter()
        .flat_map(|t| t.features.onset_env.iter())
        .fold(0.0_f64, |m, &v| m.max(v));
    let y_max = env_max.max(1.0) * 1.1;
    let mut chart = ChartBuilder::on(area)
        .caption("onset strength", ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(52)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..max_duration_s(traces), 0.0..y_max)?;
    chart
        .configure_mesh()
        .light_line_style(WHITE)
        .x_desc("time (s)")
        .y_desc("onset strength (mean dB rise per mel band)")
        .label_style(AXIS_LABEL_FONT)
        .axis_desc_style(AXIS_DESC_FONT)
        .draw()?;
    for (trace, &colour) in traces.iter().zip(PALETTE.iter().cycle()) {
        draw_markers(&mut chart, trace, colour, (0.0, y_max))?;
        let sample_rate_hz = trace.features.sample_rate_hz;
        let points = trace
            .features
            .onset_env
            .iter()
            .enumerate()
            .map(|(t, &v)| (frame_time_s(t, sample_rate_hz), v));
        chart
            .draw_series(LineSeries::new(points, colour.stroke_width(2)))?
            .label(trace.label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2))
            });
    }
    draw_legend(&mut chart)
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Vertical lines behind the curves: thin for every librosa onset, a wide translucent band for
/// the beats among them.
fn draw_markers<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    trace: &ClipTrace<'_>,
    colour: RGBColor,
    (y_low, y_high): (f64, f64),
) -> Result<(), PlotError>
where
    DB::ErrorType: 'static,
{
    let line = |t: f64, style: ShapeStyle| PathElement::new(vec![(t, y_low), (t, y_high)], style);
    let onset_style = colour.mix(0.8).stroke_width(1);
    chart
        .draw_series(
            trace
                .features
                .onset_times_s
                .iter()
                .map(|&t| line(t, onset_style)),
        )?
        .label(format!("{}: onsets (librosa)", trace.label))
        .legend(move |(x, y)| PathElement::new(vec![(x + 8, y - 6), (x + 8, y + 6)], onset_style));
    let beat_style = colour.mix(0.35).stroke_width(6);
    chart
        .draw_series(
            trace
                .features
                .beat_times_s
                .iter()
                .map(|&t| line(t, beat_style)),
        )?
        .label(format!("{}: beats", trace.label))
        .legend(move |(x, y)| PathElement::new(vec![(x + 8, y - 6), (x + 8, y + 6)], beat_style));
    Ok(())
}

fn draw_legend<'a, DB: DrawingBackend + 'a>(chart: &mut Chart<'a, DB>) -> Result<(), PlotError>
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.5))
        .label_font(LEGEND_FONT)
        .draw()?;
    Ok(())
}

fn max_duration_s(traces: &[ClipTrace<'_>]) -> f64 {
    traces
        .iter()
        .map(ClipTrace::duration_s)
        .fold(0.0, f64::max)
        .max(1e-3)
}

/// The waveform reduced to at most `columns` buckets of consecutive samples, each as
/// (centre time in s, minimum, maximum).
fn min_max_columns(samples: &[f32], sample_rate_hz: u32, columns: usize) -> Vec<(f64, f64, f64)> {
    let bucket_len = samples.len().div_ceil(columns.max(1)).max(1);
    let sr = f64::from(sample_rate_hz.max(1));
    samples
        .chunks(bucket_len)
        .enumerate()
        .map(|(i, chunk)| {
            let (low, high) = chunk
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &s| {
                    (lo.min(s), hi.max(s))
                });
            let centre_s = (i * bucket_len) as f64 / sr + chunk.len() as f64 / (2.0 * sr);
            (centre_s, f64::from(low), f64::from(high))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::ClipAnalyzer;

    fn tap(at_s: f32) -> Vec<f32> {
        (0..44_100)
            .map(|n| {
                let t = n as f32 / 44_100.0 - at_s;
                let noise = 1e-3 * ((n * 7919 % 1000) as f32 / 500.0 - 1.0);
                if t < 0.0 {
                    noise
                } else {
                    noise + 0.6 * (-t / 0.01).exp() * (2.0 * std::f32::consts::PI * 400.0 * t).sin()
                }
            })
            .collect()
    }

    fn is_png_of_size(path: &Path, width: u32, height: u32) -> bool {
        let bytes = std::fs::read(path).unwrap();
        let be = |r: std::ops::Range<usize>| u32::from_be_bytes(bytes[r].try_into().unwrap());
        bytes.starts_with(b"\x89PNG\r\n\x1a\n") && be(16..20) == width && be(20..24) == height
    }

    #[test]
    fn one_clip_figure_with_both_panels_is_written() {
        let samples = tap(0.3);
        let features = ClipAnalyzer::new(44_100, samples.len())
            .unwrap()
            .analyze(&samples)
            .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("clip.png");
        let sut = [ClipTrace {
            label: "clip",
            samples: &samples,
            features: &features,
        }];
        draw_figure(
            &path,
            "clip",
            &[Panel::Waveform, Panel::OnsetEnvelope],
            &sut,
        )
        .unwrap();
        assert!(is_png_of_size(&path, 1200, 2 * 420 + 40));
    }

    #[test]
    fn two_clips_overlay_in_a_single_panel() {
        let (a, b) = (tap(0.3), tap(0.5));
        let mut analyzer = ClipAnalyzer::new(44_100, 44_100).unwrap();
        let (fa, fb) = (analyzer.analyze(&a).unwrap(), analyzer.analyze(&b).unwrap());
        let dir = tempfile::tempdir().unwrap();
        let sut = [
            ClipTrace {
                label: "reference",
                samples: &a,
                features: &fa,
            },
            ClipTrace {
                label: "generated",
                samples: &b,
                features: &fb,
            },
        ];
        for (name, panel) in [("w.png", Panel::Waveform), ("e.png", Panel::OnsetEnvelope)] {
            let path = dir.path().join(name);
            draw_figure(&path, "overlay", &[panel], &sut).unwrap();
            assert!(is_png_of_size(&path, 1200, 420 + 40));
        }
    }

    #[test]
    fn nothing_to_draw_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("none.png");
        assert!(matches!(
            draw_figure(&path, "t", &[Panel::Waveform], &[]),
            Err(PlotError::Nothing)
        ));
        let features = ClipFeatures::default();
        let trace = [ClipTrace {
            label: "x",
            samples: &[],
            features: &features,
        }];
        assert!(matches!(
            draw_figure(&path, "t", &[], &trace),
            Err(PlotError::Nothing)
        ));
    }

    #[test]
    fn unwritable_path_is_a_draw_error() {
        let samples = tap(0.3);
        let features = ClipAnalyzer::new(44_100, samples.len())
            .unwrap()
            .analyze(&samples)
            .unwrap();
        let trace = [ClipTrace {
            label: "clip",
            samples: &samples,
            features: &features,
        }];
        let path = Path::new("/nonexistent-dir/for/plot.png");
        assert!(matches!(
            draw_figure(path, "t", &[Panel::Waveform], &trace),
            Err(PlotError::Draw(_))
        ));
    }

    #[test]
    fn min_max_columns_keep_extremes_of_each_bucket() {
        let samples = [0.0, 1.0, -1.0, 0.5, 0.25, -0.25, 0.125];
        let sut = min_max_columns(&samples, 2, 3);
        // Buckets of three samples centred at 0.75 s and 2.25 s, and a last one of one sample.
        assert_eq!(
            sut,
            vec![(0.75, -1.0, 1.0), (2.25, -0.25, 0.5), (3.25, 0.125, 0.125)]
        );
    }
}
