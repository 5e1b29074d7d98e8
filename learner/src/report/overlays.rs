//! The paper's Figs 4 and 5: [`draw`] loads the reference and the final generated clip, analyses
//! both with one `ClipAnalyzer`, and draws their waveforms and their onset strength envelopes
//! (with librosa onsets and beats) overlaid, through `shared::plot`.

use std::path::{Path, PathBuf};

use shared::features::{ClipAnalyzer, SAMPLE_RATE_HZ};
use shared::plot::{ClipTrace, Panel, draw_figure};
use shared::wav::load_wav;

use super::{FigureSpec, ONSET_OVERLAY, ReportError, WAVEFORM_OVERLAY};

/// Draws [`WAVEFORM_OVERLAY`] and [`ONSET_OVERLAY`] into `out_dir` and returns their paths;
/// `generated_label` names the generated clip in the legends.
pub fn draw(
    reference: &Path,
    generated: &Path,
    generated_label: &str,
    out_dir: &Path,
) -> Result<[PathBuf; 2], ReportError> {
    let reference_clip = load_wav(reference)?;
    let generated_clip = load_wav(generated)?;
    let max_len = reference_clip
        .samples
        .len()
        .max(generated_clip.samples.len());
    let analysis = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ReportError::Analysis { path, source }
    };
    let mut analyzer = ClipAnalyzer::new(SAMPLE_RATE_HZ, max_len).map_err(analysis(reference))?;
    let reference_features = analyzer
        .analyze(&reference_clip.samples)
        .map_err(analysis(reference))?;
    let generated_features = analyzer
        .analyze(&generated_clip.samples)
        .map_err(analysis(generated))?;
    let traces = [
        ClipTrace {
            label: "reference",
            samples: &reference_clip.samples,
            features: &reference_features,
        },
        ClipTrace {
            label: generated_label,
            samples: &generated_clip.samples,
            features: &generated_features,
        },
    ];
    let draw_one = |spec: FigureSpec, panel: Panel| {
        let path = out_dir.join(spec.file_name);
        match draw_figure(&path, spec.title, &[panel], &traces) {
            Ok(()) => Ok(path),
            Err(source) => Err(ReportError::Plot { path, source }),
        }
    };
    Ok([
        draw_one(WAVEFORM_OVERLAY, Panel::Waveform)?,
        draw_one(ONSET_OVERLAY, Panel::OnsetEnvelope)?,
    ])
}
