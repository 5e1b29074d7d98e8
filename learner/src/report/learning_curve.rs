//! The paper's Fig. 3: [`LearningCurve`] draws episode returns against the episode, their
//! moving average, a band of ± one standard deviation over the same window, and a dashed vertical
//! line where each PPO update happened.

use std::path::Path;

use plotters::element::DashedPathElement;
use plotters::prelude::*;
use shared::plot::{AXIS_DESC_FONT, AXIS_LABEL_FONT, LEGEND_FONT, PALETTE, PlotError};

use super::smoothing::WindowStats;

/// Size of the figure (pixels).
const SIZE_PX: (u32, u32) = (1200, 600);

/// The data of one learning-curve figure; episodes are numbered from 1.
#[derive(Debug, Clone, Copy)]
pub struct LearningCurve<'a> {
    /// Return of every episode, in order.
    pub returns: &'a [f64],
    /// Window stats per episode (same length as `returns`).
    pub stats: &'a [WindowStats],
    /// Length of the smoothing window (episodes), for the legend.
    pub window: usize,
    /// Positions of the PPO updates on the episode axis.
    pub update_markers: &'a [f64],
}

impl LearningCurve<'_> {
    /// Draws the figure, titled `title`, into the PNG `path`.
    pub fn draw(&self, path: &Path, title: &str) -> Result<(), PlotError> {
        if self.returns.is_empty() {
            return Err(PlotError::Nothing);
        }
        let [line_colour, ..] = PALETTE;
        let n = self.returns.len() as f64;
        let (y_low, y_high) = self.y_range();
        let root = BitMapBackend::new(path, SIZE_PX).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 24))
            .margin(16)
            .x_label_area_size(52)
            .y_label_area_size(80)
            .build_cartesian_2d(0.5..n + 0.5, y_low..y_high)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE)
            .bold_line_style(BLACK.mix(0.08))
            .x_label_formatter(&|x| format!("{x:.0}"))
            .x_desc("episode")
            .y_desc("episode return (sum of step rewards)")
            .label_style(AXIS_LABEL_FONT)
            .axis_desc_style(AXIS_DESC_FONT)
            .draw()?;

        let dot_style = RGBColor(90, 90, 90).mix(0.55).filled();
        chart
            .draw_series(
                self.returns
                    .iter()
                    .enumerate()
                    .map(|(i, &r)| Circle::new((i as f64 + 1.0, r), 2, dot_style)),
            )?
            .label("episode return")
            .legend(move |(x, y)| Circle::new((x + 8, y), 3, dot_style));

        let band_style = line_colour.mix(0.25).filled();
        let upper = self.smoothed(|s| s.mean + s.std);
        let lower = self.smoothed(|s| s.mean - s.std);
        chart
            .draw_series(std::iter::once(Polygon::new(
                upper.chain(lower.rev()).collect::<Vec<_>>(),
                band_style,
            )))?
            .label(format!(
                "± 1 standard deviation over {} episodes",
                self.window
            ))
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 16, y + 5)], band_style));

        let line_style = line_colour.stroke_width(3);
        chart
            .draw_series(LineSeries::new(self.smoothed(|s| s.mean), line_style))?
            .label(format!("moving average over {} episodes", self.window))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], line_style));

        if !self.update_markers.is_empty() {
            let style = BLACK.mix(0.45).stroke_width(1);
            chart
                .draw_series(
                    self.update_markers.iter().map(|&x| {
                        DashedPathElement::new(vec![(x, y_low), (x, y_high)], 6, 4, style)
                    }),
                )?
                .label(format!("PPO update ({})", self.update_markers.len()))
                .legend(move |(x, y)| {
                    DashedPathElement::new(vec![(x, y), (x + 16, y)], 4, 3, style)
                });
        }

        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.5))
            .label_font(LEGEND_FONT)
            .draw()?;
        root.present()?;
        Ok(())
    }

    /// `(episode, f(stats))` for every episode, in order.
    fn smoothed(
        &self,
        f: impl Fn(&WindowStats) -> f64,
    ) -> impl DoubleEndedIterator<Item = (f64, f64)> {
        self.stats
            .iter()
            .enumerate()
            .map(move |(i, s)| (i as f64 + 1.0, f(s)))
    }

    /// The y range covering every return and the band, padded by 5 % (at least ±1).
    fn y_range(&self) -> (f64, f64) {
        let band = self
            .stats
            .iter()
            .flat_map(|s| [s.mean - s.std, s.mean + s.std]);
        let (low, high) = self
            .returns
            .iter()
            .copied()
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
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curve.png");
        let sut = LearningCurve {
            returns: &returns,
            stats: &stats,
            window: 5,
            update_markers: &[],
        };
        sut.draw(&path, "curve").unwrap();
        assert!(is_png(&path));
    }

    #[test]
    fn no_episode_is_nothing_to_draw() {
        let dir = tempfile::tempdir().unwrap();
        let sut = LearningCurve {
            returns: &[],
            stats: &[],
            window: 5,
            update_markers: &[],
        };
        assert!(matches!(
            sut.draw(&dir.path().join("c.png"), "curve"),
            Err(PlotError::Nothing)
        ));
    }

    #[test]
    fn y_range_covers_returns_and_band_with_padding() {
        let returns = [0.0, 100.0];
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
            returns: &returns,
            stats: &stats,
            window: 5,
            update_markers: &[],
        };
        // Band reaches -10 and 110; 5 % of 120 is 6.
        assert_eq!(sut.y_range(), (-16.0, 116.0));
    }
}
