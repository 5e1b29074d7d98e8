//! The paper's Fig. 3: [`LearningCurve`] draws the policy's episode returns against the
//! episode, their moving average and a band of ± one standard deviation over the same window,
//! the warm start's probes and demonstrations apart (they are the script's taps, not the
//! policy's), and a dashed vertical line where each PPO update happened. When the episodes
//! record whether they matched the reference, a second panel below shows the moving share of
//! the policy's episodes that did, and the success of each held-out check (references the run
//! never trained on) where the run made them.

use std::path::Path;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use shared::plot::{AXIS_DESC_FONT, AXIS_LABEL_FONT, LEGEND_FONT, PALETTE, PlotError};

use super::smoothing::WindowStats;

/// Size of the figure with the match panel (pixels).
const SIZE_PX: (u32, u32) = (1200, 900);
/// Size of the figure without it (pixels).
const RETURNS_ONLY_PX: (u32, u32) = (1200, 600);
/// Share of the height the returns panel takes when the match panel is drawn.
const RETURNS_SHARE: f64 = 0.64;

/// The data of one learning-curve figure; episodes are numbered from 1.
#[derive(Debug, Clone, Copy)]
pub struct LearningCurve<'a> {
    /// Episodes played in all, probes and demonstrations included (the x range).
    pub episodes: usize,
    /// The policy's episodes, in order: `(episode, return)`.
    pub policy: &'a [(f64, f64)],
    /// Window stats over the policy's returns (same length as `policy`).
    pub stats: &'a [WindowStats],
    /// Length of the smoothing window (policy episodes), for the legend.
    pub window: usize,
    /// The warm start's probes and demonstrations: `(episode, return)`.
    pub scripted: &'a [(f64, f64)],
    /// The moving share of the policy's episodes that matched the reference, `(episode,
    /// share)`, if the episodes record it.
    pub match_share: Option<&'a [(f64, f64)]>,
    /// Positions of the PPO updates on the episode axis.
    pub update_markers: &'a [f64],
    /// The held-out checks' success, `(episode, share)`, if the run made any.
    pub held_out: &'a [(f64, f64)],
}

impl LearningCurve<'_> {
    /// Draws the figure, titled `title`, into the PNG `path`.
    pub fn draw(&self, path: &Path, title: &str) -> Result<(), PlotError> {
        if self.policy.is_empty() && self.scripted.is_empty() {
            return Err(PlotError::Nothing);
        }
        let lower_panel = self.match_share.is_some() || !self.held_out.is_empty();
        let size = if lower_panel {
            SIZE_PX
        } else {
            RETURNS_ONLY_PX
        };
        let root = BitMapBackend::new(path, size).into_drawing_area();
        root.fill(&WHITE)?;
        let root = root.titled(title, ("sans-serif", 24))?;
        if lower_panel {
            let split = (f64::from(size.1) * RETURNS_SHARE) as u32;
            let (top, bottom) = root.split_vertically(split);
            self.draw_returns(&top)?;
            self.draw_match_share(&bottom, self.match_share.unwrap_or_default())?;
        } else {
            self.draw_returns(&root)?;
        }
        root.present()?;
        Ok(())
    }

    fn draw_returns(&self, area: &DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), PlotError> {
        let [line_colour, script_colour, ..] = PALETTE;
        let n = self.episodes.max(1) as f64;
        let (y_low, y_high) = self.y_range();
        let mut chart = ChartBuilder::on(area)
            .margin(16)
            .x_label_area_size(52)
            .y_label_area_size(80)
            .build_cartesian_2d(0.5..n + 0.5, y_low..y_high)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE)
            .bold_line_style(BLACK.mix(0.08))
            .x_label_formatter(&|x| format!("{x:.0}"))
            .x_desc("episode (every episode the hand played)")
            .y_desc("episode return (sum of step rewards)")
            .label_style(AXIS_LABEL_FONT)
            .axis_desc_style(AXIS_DESC_FONT)
            .draw()?;

        let dot_style = RGBColor(90, 90, 90).mix(0.55).filled();
        chart
            .draw_series(self.policy.iter().map(|&p| Circle::new(p, 2, dot_style)))?
            .label("policy episode return")
            .legend(move |(x, y)| Circle::new((x + 8, y), 3, dot_style));
        if !self.scripted.is_empty() {
            let script_style = script_colour.filled();
            chart
                .draw_series(
                    self.scripted
                        .iter()
                        .map(|&p| TriangleMarker::new(p, 5, script_style)),
                )?
                .label(format!(
                    "warm start: probe or demonstration ({})",
                    self.scripted.len()
                ))
                .legend(move |(x, y)| TriangleMarker::new((x + 8, y), 5, script_style));
        }

        if !self.policy.is_empty() {
            let band_style = line_colour.mix(0.25).filled();
            let upper = self.smoothed(|s| s.mean + s.std);
            let lower = self.smoothed(|s| s.mean - s.std);
            chart
                .draw_series(std::iter::once(Polygon::new(
                    upper.chain(lower.rev()).collect::<Vec<_>>(),
                    band_style,
                )))?
                .label(format!(
                    "± 1 standard deviation over {} policy episodes",
                    self.window
                ))
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 16, y + 5)], band_style));
            let line_style = line_colour.stroke_width(3);
            chart
                .draw_series(LineSeries::new(self.smoothed(|s| s.mean), line_style))?
                .label(format!(
                    "moving average over {} policy episodes",
                    self.window
                ))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], line_style));
        }
        self.draw_update_markers(&mut chart, (y_low, y_high), true)?;
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.5))
            .label_font(LEGEND_FONT)
            .draw()?;
        Ok(())
    }

    fn draw_match_share(
        &self,
        area: &DrawingArea<BitMapBackend<'_>, Shift>,
        share: &[(f64, f64)],
    ) -> Result<(), PlotError> {
        let [_, _, match_colour, held_out_colour] = PALETTE;
        let n = self.episodes.max(1) as f64;
        // A caption, not a legend: a legend inside the panel would hide the curve wherever it
        // runs, near 100 % or near 0.
        let mut caption = format!(
            "line: share of the last {} policy episodes that matched the reference",
            self.window
        );
        if !self.held_out.is_empty() {
            caption.push_str("; squares: success on the held-out references at each check");
        }
        let mut chart = ChartBuilder::on(area)
            .margin(16)
            .caption(caption, LEGEND_FONT)
            .x_label_area_size(52)
            .y_label_area_size(80)
            .build_cartesian_2d(0.5..n + 0.5, 0.0..1.05)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE)
            .bold_line_style(BLACK.mix(0.08))
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| format!("{:.0} %", y * 100.0))
            .x_desc("episode")
            .y_desc("policy episodes that match")
            .label_style(AXIS_LABEL_FONT)
            .axis_desc_style(AXIS_DESC_FONT)
            .draw()?;
        let style = match_colour.stroke_width(3);
        chart.draw_series(LineSeries::new(share.iter().copied(), style))?;
        if !self.held_out.is_empty() {
            chart.draw_series(LineSeries::new(
                self.held_out.iter().copied(),
                held_out_colour.stroke_width(1),
            ))?;
            let square = held_out_colour.filled();
            chart.draw_series(self.held_out.iter().map(|&point| {
                EmptyElement::at(point) + Rectangle::new([(-5, -5), (5, 5)], square)
            }))?;
        }
        self.draw_update_markers(&mut chart, (0.0, 1.05), false)?;
        Ok(())
    }

    fn draw_update_markers<DB: DrawingBackend>(
        &self,
        chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
        (y_low, y_high): (f64, f64),
        with_label: bool,
    ) -> Result<(), PlotError>
    where
        PlotError: From<DrawingAreaErrorKind<DB::ErrorType>>,
    {
        if self.update_markers.is_empty() {
            return Ok(());
        }
        let style = BLACK.mix(0.45).stroke_width(1);
        let series = chart.draw_series(
            self.update_markers
                .iter()
                .map(|&x| DashedPathElement::new(vec![(x, y_low), (x, y_high)], 6, 4, style)),
        )?;
        if with_label {
            series
                .label(format!("PPO update ({})", self.update_markers.len()))
                .legend(move |(x, y)| {
                    DashedPathElement::new(vec![(x, y), (x + 16, y)], 4, 3, style)
                });
        }
        Ok(())
    }

    /// `(episode, f(stats))` for every policy episode, in order.
    fn smoothed(
        &self,
        f: impl Fn(&WindowStats) -> f64,
    ) -> impl DoubleEndedIterator<Item = (f64, f64)> {
        self.policy
            .iter()
            .zip(self.stats)
            .map(move |(&(x, _), s)| (x, f(s)))
    }

    /// The y range covering every return and the band, padded by 5 % (at least ±1).
    fn y_range(&self) -> (f64, f64) {
        let band = self
            .stats
            .iter()
            .flat_map(|s| [s.mean - s.std, s.mean + s.std]);
        let (low, high) = self
            .policy
            .iter()
            .chain(self.scripted)
            .map(|&(_, r)| r)
            .chain(band)
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            });
        if low > high {
            return (-1.0, 1.0);
        }
        let pad = ((high - low) * 0.05).max(1.0);
        (low - pad, high + pad)
    }
}

#[cfg(test)]
mod tests {
    use super::super::fixture::is_png;
    use super::super::smoothing::centred_window_stats;
    use super::*;

    #[test]
    fn a_curve_without_update_markers_is_drawn() {
        let returns = [1.0, 3.0, 2.0, 5.0, 4.0, 6.0];
        let stats = centred_window_stats(&returns, 5);
        let policy: Vec<(f64, f64)> = returns
            .iter()
            .enumerate()
            .map(|(i, &r)| (i as f64 + 3.0, r))
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curve.png");
        let sut = LearningCurve {
            episodes: 8,
            policy: &policy,
            stats: &stats,
            window: 5,
            scripted: &[(1.0, 0.5), (2.0, 0.7)],
            match_share: None,
            update_markers: &[],
            held_out: &[],
        };
        sut.draw(&path, "curve").unwrap();
        assert!(is_png(&path));
        let with_share = LearningCurve {
            match_share: Some(&[(3.0, 0.0), (8.0, 0.5)]),
            update_markers: &[4.5],
            ..sut
        };
        with_share.draw(&path, "curve").unwrap();
        assert!(is_png(&path));
        let with_held_out = LearningCurve {
            held_out: &[(2.5, 0.25), (6.5, 0.75)],
            ..with_share
        };
        with_held_out.draw(&path, "curve").unwrap();
        assert!(is_png(&path));
    }

    #[test]
    fn no_episode_is_nothing_to_draw() {
        let dir = tempfile::tempdir().unwrap();
        let sut = LearningCurve {
            episodes: 0,
            policy: &[],
            stats: &[],
            window: 5,
            scripted: &[],
            match_share: None,
            update_markers: &[],
            held_out: &[],
        };
        assert!(matches!(
            sut.draw(&dir.path().join("c.png"), "curve"),
            Err(PlotError::Nothing)
        ));
    }

    #[test]
    fn y_range_covers_returns_and_band_with_padding() {
        let policy = [(1.0, 0.0), (2.0, 100.0)];
        let stats = [
            WindowStats {
                mean: 50.0,
                std: 60.0,
            },
            WindowStats {
                mean: 50.0,
                std: 0.0,
            },
        ];
        let sut = LearningCurve {
            episodes: 2,
            policy: &policy,
            stats: &stats,
            window: 5,
            scripted: &[],
            match_share: None,
            update_markers: &[],
            held_out: &[],
        };
        // Band reaches -10 and 110; 5 % of 120 is 6.
        assert_eq!(sut.y_range(), (-16.0, 116.0));
    }
}
