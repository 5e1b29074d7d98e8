//! Mono 16-bit WAV files for clips: [`read_mono`] and [`write_mono_i16`].

use std::path::Path;

use thiserror::Error;

/// A WAV file that could not be read or written.
#[derive(Debug, Error)]
pub enum WavError {
    /// The file could not be opened, parsed or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// What hound reported.
        source: hound::Error,
    },
}

fn io(path: &Path) -> impl FnOnce(hound::Error) -> WavError + '_ {
    move |source| WavError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Reads a WAV as mono samples in [-1, 1] (channels averaged) and its sample rate.
pub fn read_mono(path: &Path) -> Result<(Vec<f32>, u32), WavError> {
    let mut reader = hound::WavReader::open(path).map_err(io(path))?;
    let spec = reader.spec();
    let channels = usize::from(spec.channels.max(1));
    let interleaved: Vec<f32> = match spec.sample_format {
        hound::SampleFormat::Int => {
            let scale = 1.0 / (1u64 << (spec.bits_per_sample.max(1) - 1)) as f32;
            reader
                .samples::<i32>()
                .map(|s| s.map(|v| v as f32 * scale))
                .collect::<Result<_, _>>()
                .map_err(io(path))?
        }
        hound::SampleFormat::Float => reader
            .samples::<f32>()
            .collect::<Result<_, _>>()
            .map_err(io(path))?,
    };
    let mono = interleaved
        .chunks(channels)
        .map(|frame| frame.iter().sum::<f32>() / frame.len() as f32)
        .collect();
    Ok((mono, spec.sample_rate))
}

/// Writes int16 mono samples at `sample_rate_hz`.
pub fn write_mono_i16(path: &Path, samples: &[i16], sample_rate_hz: u32) -> Result<(), WavError> {
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: sample_rate_hz,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut writer = hound::WavWriter::create(path, spec).map_err(io(path))?;
    for s in samples {
        writer.write_sample(*s).map_err(io(path))?;
    }
    writer.finalize().map_err(io(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_written_clip_reads_back_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.wav");
        let samples = [0i16, 1, -1, 32_767, -32_768, 1234];
        write_mono_i16(&path, &samples, 44_100).unwrap();
        let (back, rate) = read_mono(&path).unwrap();
        assert_eq!(rate, 44_100);
        let back: Vec<i16> = back.iter().map(|v| (v * 32_768.0) as i16).collect();
        assert_eq!(back, samples);
    }

    #[test]
    fn a_missing_file_names_its_path() {
        let err = read_mono(Path::new("/nonexistent/clip.wav")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/clip.wav"));
    }
}
