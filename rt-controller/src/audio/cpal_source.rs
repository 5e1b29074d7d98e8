//! The microphone through cpal (ALSA on Linux): [`CpalMicrophone`] implements
//! [`AudioSource`]; [`CpalSettings`] chooses the device; [`CaptureWriter`] is what runs in the
//! audio callback; [`list_input_devices`] describes the inputs for the `devices` command.
//!
//! # Choices
//!
//! | Question | Answer |
//! |---|---|
//! | which device | a case-insensitive substring of the device's name or id (`alsa:hw:CARD=H6,DEV=0`), else the default input |
//! | sample rate | 44.1 kHz only. A device that cannot capture at 44.1 kHz is refused with the rates it offers: resampling does not belong in the real-time path, and ALSA's `plughw:` devices resample in the driver if needed |
//! | channels | mono preferred; any other count is downmixed to mono (mean of the channels) in the callback |
//! | sample format | i16, then i32, then f32, converted to f32 in [-1, 1] |
//! | period | about 10 ms (441 frames) when the device allows it |
//!
//! # The callback
//!
//! The callback only downmixes into fixed [`AudioBlock`]s and pushes them into the
//! preallocated ring ([`super::ring`]); it never allocates, locks or blocks. Each block carries
//! the capture time of its first sample on `CLOCK_MONOTONIC` ([`MonotonicClock::read_ns`]).
//! cpal's ALSA timestamps count from the stream's creation, so the callback maps them itself:
//! it reads `CLOCK_MONOTONIC` on entry and subtracts how long before the callback instant the
//! data was captured (`callback − capture`, the buffering delay cpal reports). Blocks never
//! overlap in time: a block never starts before the previous one ended.
//!
//! Ring overruns and stream errors are counted with atomics; a fatal stream error (device
//! gone, stream invalidated) makes `drain` fail after the queued blocks are delivered.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use cpal::traits::{DeviceTrait, HostTrait, StreamTrait};
use cpal::{
    FromSample, Sample, SampleFormat, SizedSample, StreamConfig, SupportedStreamConfigRange,
};
use thiserror::Error;

use super::ring::{AudioBlock, BlockConsumer, BlockProducer, block_ring};
use super::{AudioError, AudioSource, AudioStats, TimedBlock};
use crate::clock::MonotonicClock;

/// The only capture rate (Hz).
pub const SAMPLE_RATE_HZ: u32 = 44_100;
/// Preferred callback period (frames): 10 ms at 44.1 kHz.
pub const PREFERRED_PERIOD_FRAMES: u32 = 441;
/// Sample formats the callback converts, best first.
const FORMAT_PREFERENCE: [SampleFormat; 3] =
    [SampleFormat::I16, SampleFormat::I32, SampleFormat::F32];

/// Which input to open and how much to buffer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CpalSettings {
    /// Substring of the device's name or id; `None` = the default input.
    pub device: Option<String>,
    /// Ring capacity in blocks of [`super::ring::BLOCK_CAPACITY`] samples (512 ≈ 5.9 s at
    /// 44.1 kHz).
    pub ring_blocks: usize,
}

impl Default for CpalSettings {
    fn default() -> Self {
        Self {
            device: None,
            ring_blocks: 512,
        }
    }
}

/// Why an input could not be opened or listed. Not on the real-time path, so it carries text.
#[derive(Debug, Error)]
pub enum CpalOpenError {
    /// There is no usable input device at all.
    #[error("no audio input device: {reason}")]
    NoInputDevice {
        /// What the host reported.
        reason: String,
    },
    /// No input's name or id contains the requested text.
    #[error("no audio input matches {wanted:?}; inputs: {available}")]
    DeviceNotFound {
        /// The requested substring.
        wanted: String,
        /// The inputs that exist, comma-separated.
        available: String,
    },
    /// The device cannot capture at 44.1 kHz.
    #[error(
        "{device} cannot capture at {SAMPLE_RATE_HZ} Hz (it offers {supported}); soundtap does \
         not resample in the real-time path: pick a device or an ALSA `plughw:` alias that \
         offers 44.1 kHz"
    )]
    UnsupportedRate {
        /// Device label.
        device: String,
        /// The rate ranges it offers.
        supported: String,
    },
    /// The device offers 44.1 kHz only in formats the callback does not convert.
    #[error("{device} offers no i16, i32 or f32 capture at {SAMPLE_RATE_HZ} Hz")]
    UnsupportedFormat {
        /// Device label.
        device: String,
    },
    /// The audio backend failed.
    #[error("audio backend error while {action}")]
    Backend {
        /// What was being done.
        action: String,
        /// The cause.
        #[source]
        source: cpal::Error,
    },
}

/// The device's capture settings as opened.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CaptureFormat {
    /// Device channels (downmixed to mono).
    pub channels: u16,
    /// Device sample format.
    pub sample_format: SampleFormat,
    /// Requested period (frames), if the device let one be chosen.
    pub period_frames: Option<u32>,
}

/// Picks the capture format for 44.1 kHz from the ranges a device offers: fewest channels
/// (mono first), then i16, i32, f32.
pub fn choose_format(
    device: &str,
    ranges: &[SupportedStreamConfigRange],
) -> Result<CaptureFormat, CpalOpenError> {
    let at_rate: Vec<&SupportedStreamConfigRange> = ranges
        .iter()
        .filter(|r| r.min_sample_rate() <= SAMPLE_RATE_HZ && SAMPLE_RATE_HZ <= r.max_sample_rate())
        .collect();
    if at_rate.is_empty() {
        return Err(CpalOpenError::UnsupportedRate {
            device: device.to_owned(),
            supported: describe_rates(ranges),
        });
    }
    let best = at_rate
        .iter()
        .filter_map(|r| {
            let rank = FORMAT_PREFERENCE
                .iter()
                .position(|f| *f == r.sample_format())?;
            Some(((r.channels(), rank), *r))
        })
        .min_by_key(|(key, _)| *key)
        .map(|(_, r)| r)
        .ok_or_else(|| CpalOpenError::UnsupportedFormat {
            device: device.to_owned(),
        })?;
    let period_frames = match *best.buffer_size() {
        cpal::SupportedBufferSize::Range { min, max } if min <= max => {
            Some(PREFERRED_PERIOD_FRAMES.clamp(min, max))
        }
        _ => None,
    };
    Ok(CaptureFormat {
        channels: best.channels(),
        sample_format: best.sample_format(),
        period_frames,
    })
}

/// Merged rate ranges of `ranges` as text, e.g. `8000-48000 Hz, 96000 Hz`.
fn describe_rates(ranges: &[SupportedStreamConfigRange]) -> String {
    let merged = merge_rate_ranges(ranges);
    if merged.is_empty() {
        return "no rates".to_owned();
    }
    format_rate_ranges(&merged)
}

/// Rate ranges (Hz) as text: `lo-hi Hz`, or `rate Hz` for a single rate, comma-separated.
pub fn format_rate_ranges(ranges_hz: &[(u32, u32)]) -> String {
    ranges_hz
        .iter()
        .map(|&(lo, hi)| {
            if lo == hi {
                format!("{lo} Hz")
            } else {
                format!("{lo}-{hi} Hz")
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The union of the ranges' rate intervals, sorted and merged.
pub fn merge_rate_ranges(ranges: &[SupportedStreamConfigRange]) -> Vec<(u32, u32)> {
    let mut spans: Vec<(u32, u32)> = ranges
        .iter()
        .map(|r| (r.min_sample_rate(), r.max_sample_rate()))
        .collect();
    spans.sort_unstable();
    let mut merged: Vec<(u32, u32)> = Vec::with_capacity(spans.len());
    for (lo, hi) in spans {
        match merged.last_mut() {
            Some(last) if lo <= last.1.saturating_add(1) => last.1 = last.1.max(hi),
            _ => merged.push((lo, hi)),
        }
    }
    merged
}

/// Capture time of a callback's first frame on `CLOCK_MONOTONIC` (ns), from the monotonic time
/// read on entry and cpal's stream-relative callback and capture instants (ns).
pub fn capture_time_ns(mono_now_ns: u64, callback_ns: u128, capture_ns: u128) -> u64 {
    let delay_ns = u64::try_from(callback_ns.saturating_sub(capture_ns)).unwrap_or(u64::MAX);
    mono_now_ns.saturating_sub(delay_ns)
}

/// Nanoseconds spanned by `frames` at [`SAMPLE_RATE_HZ`].
fn frames_to_ns(frames: usize) -> u64 {
    (frames as u64).saturating_mul(1_000_000_000) / u64::from(SAMPLE_RATE_HZ)
}

/// The audio callback's work: interleaved device samples in, mono timestamped blocks out.
#[derive(Debug)]
pub struct CaptureWriter {
    producer: BlockProducer,
    channels: usize,
    next_start_ns: u64,
}

impl CaptureWriter {
    /// A writer for `channels`-channel input feeding `producer`.
    pub fn new(producer: BlockProducer, channels: u16) -> Self {
        Self {
            producer,
            channels: usize::from(channels.max(1)),
            next_start_ns: 0,
        }
    }

    /// Downmixes interleaved `data` whose first frame was captured at `t_first_ns` and queues it
    /// in blocks; a trailing partial frame is ignored. Never allocates.
    pub fn write_interleaved<T>(&mut self, data: &[T], t_first_ns: u64)
    where
        T: Sample,
        f32: FromSample<T>,
    {
        let start_ns = t_first_ns.max(self.next_start_ns);
        let scale = 1.0 / self.channels as f32;
        let mut frames_done = 0usize;
        let mut block = AudioBlock::new(start_ns);
        for frame in data.chunks_exact(self.channels) {
            let sum: f32 = frame.iter().map(|&s| f32::from_sample(s)).sum();
            block.push(sum * scale);
            frames_done += 1;
            if block.is_full() {
                self.producer.push(block);
                block = AudioBlock::new(start_ns.saturating_add(frames_to_ns(frames_done)));
            }
        }
        if !block.is_empty() {
            self.producer.push(block);
        }
        self.next_start_ns = start_ns.saturating_add(frames_to_ns(frames_done));
    }
}

/// Stream errors seen by the error callback.
#[derive(Debug, Default)]
struct StreamHealth {
    errors: AtomicU64,
    failed: AtomicBool,
}

impl StreamHealth {
    fn record(&self, kind: cpal::ErrorKind) {
        self.errors.fetch_add(1, Ordering::Relaxed);
        if matches!(
            kind,
            cpal::ErrorKind::DeviceNotAvailable
                | cpal::ErrorKind::StreamInvalidated
                | cpal::ErrorKind::HostUnavailable
        ) {
            self.failed.store(true, Ordering::Release);
        }
    }
}

/// A cpal input stream at 44.1 kHz delivering mono timestamped blocks.
pub struct CpalMicrophone {
    stream: cpal::Stream,
    consumer: BlockConsumer,
    health: Arc<StreamHealth>,
    started: bool,
    label: String,
    format: CaptureFormat,
}

impl std::fmt::Debug for CpalMicrophone {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CpalMicrophone")
            .field("label", &self.label)
            .field("format", &self.format)
            .field("started", &self.started)
            .finish_non_exhaustive()
    }
}

fn backend(action: &str) -> impl FnOnce(cpal::Error) -> CpalOpenError + '_ {
    move |source| CpalOpenError::Backend {
        action: action.to_owned(),
        source,
    }
}

/// `name (id)` for messages.
fn device_label(device: &cpal::Device) -> String {
    let name = device
        .description()
        .map(|d| d.name().to_owned())
        .unwrap_or_else(|_| device.to_string());
    match device.id() {
        Ok(id) => format!("{name} ({id})"),
        Err(_) => name,
    }
}

/// True when `wanted` (case-insensitive) occurs in the device's name, description or id.
fn device_matches(device: &cpal::Device, wanted: &str) -> bool {
    let wanted = wanted.to_lowercase();
    let mut texts = vec![device.to_string()];
    if let Ok(description) = device.description() {
        texts.push(description.name().to_owned());
    }
    if let Ok(id) = device.id() {
        texts.push(id.to_string());
    }
    texts.iter().any(|t| t.to_lowercase().contains(&wanted))
}

fn select_device(host: &cpal::Host, wanted: Option<&str>) -> Result<cpal::Device, CpalOpenError> {
    match wanted {
        None => {
            let device =
                host.default_input_device()
                    .ok_or_else(|| CpalOpenError::NoInputDevice {
                        reason: "the audio host reports no default input".to_owned(),
                    })?;
            // ALSA without a sound card still returns a "default" device; it fails here.
            device
                .default_input_config()
                .map_err(|e| CpalOpenError::NoInputDevice {
                    reason: format!("the default input is not usable ({e})"),
                })?;
            Ok(device)
        }
        Some(wanted) => {
            let inputs: Vec<cpal::Device> = host
                .input_devices()
                .map_err(backend("listing audio inputs"))?
                .collect();
            let available = inputs
                .iter()
                .map(device_label)
                .collect::<Vec<_>>()
                .join(", ");
            inputs
                .into_iter()
                .find(|d| device_matches(d, wanted))
                .ok_or_else(|| CpalOpenError::DeviceNotFound {
                    wanted: wanted.to_owned(),
                    available: if available.is_empty() {
                        "none".to_owned()
                    } else {
                        available
                    },
                })
        }
    }
}

fn build_stream<T>(
    device: &cpal::Device,
    config: StreamConfig,
    mut writer: CaptureWriter,
    health: Arc<StreamHealth>,
) -> Result<cpal::Stream, cpal::Error>
where
    T: SizedSample,
    f32: FromSample<T>,
{
    device.build_input_stream::<T, _, _>(
        config,
        move |data: &[T], info: &cpal::InputCallbackInfo| {
            let stamp = info.timestamp();
            let t_first_ns = capture_time_ns(
                MonotonicClock::read_ns(),
                stamp.callback.as_nanos(),
                stamp.capture.as_nanos(),
            );
            writer.write_interleaved(data, t_first_ns);
        },
        move |e: cpal::Error| health.record(e.kind()),
        None,
    )
}

impl CpalMicrophone {
    /// Opens the input (paused until `start`).
    pub fn open(settings: &CpalSettings) -> Result<Self, CpalOpenError> {
        let host = cpal::default_host();
        let device = select_device(&host, settings.device.as_deref())?;
        let label = device_label(&device);
        let ranges: Vec<SupportedStreamConfigRange> = device
            .supported_input_configs()
            .map_err(backend("querying the input's formats"))?
            .collect();
        let format = choose_format(&label, &ranges)?;
        let config = StreamConfig {
            channels: format.channels,
            sample_rate: SAMPLE_RATE_HZ,
            buffer_size: format
                .period_frames
                .map_or(cpal::BufferSize::Default, cpal::BufferSize::Fixed),
        };
        let (producer, consumer) = block_ring(settings.ring_blocks);
        let writer = CaptureWriter::new(producer, format.channels);
        let health = Arc::new(StreamHealth::default());
        let errors = Arc::clone(&health);
        let stream = match format.sample_format {
            SampleFormat::I16 => build_stream::<i16>(&device, config, writer, errors),
            SampleFormat::I32 => build_stream::<i32>(&device, config, writer, errors),
            _ => build_stream::<f32>(&device, config, writer, errors),
        }
        .map_err(backend("opening the input stream"))?;
        Ok(Self {
            stream,
            consumer,
            health,
            started: false,
            label,
            format,
        })
    }

    /// `name (id)` of the opened device.
    pub fn device_label(&self) -> &str {
        &self.label
    }

    /// The device format as opened.
    pub fn format(&self) -> CaptureFormat {
        self.format
    }
}

impl AudioSource for CpalMicrophone {
    fn sample_rate_hz(&self) -> u32 {
        SAMPLE_RATE_HZ
    }

    fn start(&mut self, _now_ns: u64) -> Result<(), AudioError> {
        // ALSA streams do not start by themselves in cpal 0.18.
        self.stream.play().map_err(|_| AudioError::StreamFailed)?;
        self.started = true;
        Ok(())
    }

    /// Delivers every queued block; the capture side only ever queues blocks captured before
    /// now, so `now_ns` needs no filtering here.
    fn drain(
        &mut self,
        _now_ns: u64,
        sink: &mut dyn FnMut(TimedBlock<'_>),
    ) -> Result<usize, AudioError> {
        if !self.started {
            return Err(AudioError::NotStarted);
        }
        let mut delivered = 0usize;
        while let Some(block) = self.consumer.pop() {
            delivered += block.len();
            sink(block.as_timed());
        }
        if self.health.failed.load(Ordering::Acquire) {
            return Err(AudioError::StreamFailed);
        }
        Ok(delivered)
    }

    fn stop(&mut self) {
        // A stream that cannot pause is dropped with the microphone; nothing more to do here.
        let _ = self.stream.pause();
        self.started = false;
    }

    fn stats(&self) -> AudioStats {
        AudioStats {
            overruns: self.consumer.overruns(),
            stream_errors: self.health.errors.load(Ordering::Relaxed),
        }
    }
}

/// What an input device offers, for the `devices` command.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InputDeviceInfo {
    /// `name (id)`.
    pub label: String,
    /// True for the host's default input.
    pub is_default: bool,
    /// Its formats, or why they could not be read.
    pub capabilities: Result<InputCapabilities, String>,
}

/// Summary of a device's supported capture configurations.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InputCapabilities {
    /// Distinct channel counts, ascending.
    pub channels: Vec<u16>,
    /// Merged sample-rate ranges (Hz).
    pub rate_ranges_hz: Vec<(u32, u32)>,
    /// Distinct sample formats (`i16`, `f32`...).
    pub formats: Vec<String>,
    /// What [`CpalMicrophone::open`] would choose, or why it would refuse.
    pub capture: Result<CaptureFormat, String>,
}

/// Describes every input the default host lists.
pub fn list_input_devices() -> Result<Vec<InputDeviceInfo>, CpalOpenError> {
    let host = cpal::default_host();
    let default_id = host.default_input_device().and_then(|d| d.id().ok());
    let devices = host
        .input_devices()
        .map_err(backend("listing audio inputs"))?;
    Ok(devices
        .map(|device| {
            let label = device_label(&device);
            let is_default = default_id.is_some() && device.id().ok() == default_id;
            let capabilities = device
                .supported_input_configs()
                .map(|ranges| summarize(&label, &ranges.collect::<Vec<_>>()))
                .map_err(|e| e.to_string());
            InputDeviceInfo {
                label,
                is_default,
                capabilities,
            }
        })
        .collect())
}

fn summarize(label: &str, ranges: &[SupportedStreamConfigRange]) -> InputCapabilities {
    let mut channels: Vec<u16> = ranges.iter().map(|r| r.channels()).collect();
    channels.sort_unstable();
    channels.dedup();
    let mut formats: Vec<String> = ranges
        .iter()
        .map(|r| r.sample_format().to_string())
        .collect();
    formats.sort();
    formats.dedup();
    InputCapabilities {
        channels,
        rate_ranges_hz: merge_rate_ranges(ranges),
        formats,
        capture: choose_format(label, ranges).map_err(|e| e.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::audio::ring::BLOCK_CAPACITY;
    use cpal::SupportedBufferSize;

    fn range(channels: u16, lo: u32, hi: u32, format: SampleFormat) -> SupportedStreamConfigRange {
        SupportedStreamConfigRange::new(
            channels,
            lo,
            hi,
            SupportedBufferSize::Range { min: 64, max: 8192 },
            format,
        )
    }

    fn writer_with_ring(channels: u16) -> (CaptureWriter, BlockConsumer) {
        let (producer, consumer) = block_ring(64);
        (CaptureWriter::new(producer, channels), consumer)
    }

    fn drain_all(consumer: &BlockConsumer) -> Vec<AudioBlock> {
        std::iter::from_fn(|| consumer.pop()).collect()
    }

    #[test]
    fn mono_i16_at_44k1_is_preferred_over_stereo_and_float() {
        let ranges = [
            range(2, 8_000, 48_000, SampleFormat::F32),
            range(1, 8_000, 48_000, SampleFormat::F32),
            range(1, 8_000, 48_000, SampleFormat::I16),
            range(2, 8_000, 48_000, SampleFormat::I16),
        ];
        let sut = choose_format("dev", &ranges).unwrap();
        assert_eq!((sut.channels, sut.sample_format), (1, SampleFormat::I16));
        assert_eq!(sut.period_frames, Some(PREFERRED_PERIOD_FRAMES));
    }

    #[test]
    fn a_stereo_only_device_is_opened_in_stereo() {
        let ranges = [range(2, 44_100, 44_100, SampleFormat::I32)];
        let sut = choose_format("dev", &ranges).unwrap();
        assert_eq!((sut.channels, sut.sample_format), (2, SampleFormat::I32));
    }

    #[test]
    fn a_device_without_44k1_is_refused_naming_its_rates() {
        let ranges = [
            range(2, 48_000, 48_000, SampleFormat::I16),
            range(1, 96_000, 192_000, SampleFormat::I16),
        ];
        let err = choose_format("USB mic (alsa:hw:1)", &ranges).unwrap_err();
        let text = err.to_string();
        assert!(matches!(err, CpalOpenError::UnsupportedRate { .. }));
        assert!(text.contains("USB mic"), "{text}");
        assert!(text.contains("48000 Hz, 96000-192000 Hz"), "{text}");
        assert!(text.contains("44100"), "{text}");
    }

    #[test]
    fn a_device_with_only_exotic_formats_at_44k1_is_refused() {
        let ranges = [range(1, 44_100, 48_000, SampleFormat::U8)];
        let err = choose_format("dev", &ranges).unwrap_err();
        assert!(
            matches!(err, CpalOpenError::UnsupportedFormat { .. }),
            "{err}"
        );
    }

    #[test]
    fn period_is_clamped_into_the_device_range_or_left_default() {
        let tight = [SupportedStreamConfigRange::new(
            1,
            44_100,
            44_100,
            SupportedBufferSize::Range {
                min: 1024,
                max: 4096,
            },
            SampleFormat::I16,
        )];
        assert_eq!(
            choose_format("d", &tight).unwrap().period_frames,
            Some(1024)
        );
        let unknown = [SupportedStreamConfigRange::new(
            1,
            44_100,
            44_100,
            SupportedBufferSize::Unknown,
            SampleFormat::I16,
        )];
        assert_eq!(choose_format("d", &unknown).unwrap().period_frames, None);
    }

    #[test]
    fn rate_ranges_merge_when_they_touch_or_overlap() {
        let ranges = [
            range(1, 44_100, 48_000, SampleFormat::I16),
            range(2, 8_000, 44_100, SampleFormat::I16),
            range(1, 96_000, 96_000, SampleFormat::I16),
        ];
        assert_eq!(
            merge_rate_ranges(&ranges),
            vec![(8_000, 48_000), (96_000, 96_000)]
        );
    }

    #[test]
    fn capture_time_subtracts_the_reported_buffering_delay() {
        // Stream-relative: callback at 2.000 s, capture 5 ms earlier; monotonic now 100 s.
        assert_eq!(
            capture_time_ns(100_000_000_000, 2_000_000_000, 1_995_000_000),
            99_995_000_000
        );
        // A capture instant after the callback (never reported) is treated as no delay.
        assert_eq!(capture_time_ns(10, 5, 9), 10);
        assert_eq!(capture_time_ns(10, 1_000, 0), 0);
    }

    #[test]
    fn stereo_is_downmixed_to_the_mean_of_the_channels() {
        let (mut sut, ring) = writer_with_ring(2);
        sut.write_interleaved(&[0.5f32, 0.25, -1.0, 1.0, 0.2, 0.4], 1_000);
        let blocks = drain_all(&ring);
        assert_eq!(blocks.len(), 1);
        let samples = blocks[0].samples();
        assert_eq!(samples.len(), 3);
        assert!((samples[0] - 0.375).abs() < 1e-7);
        assert!(samples[1].abs() < 1e-7);
        assert!((samples[2] - 0.3).abs() < 1e-7);
        assert_eq!(blocks[0].t_first_ns, 1_000);
    }

    #[test]
    fn i16_samples_are_scaled_to_unit_range() {
        let (mut sut, ring) = writer_with_ring(1);
        sut.write_interleaved(&[i16::MIN, 0i16, 16_384], 0);
        let samples = drain_all(&ring)[0].samples().to_vec();
        assert_eq!(samples, vec![-1.0, 0.0, 0.5]);
    }

    #[test]
    fn long_callbacks_split_into_blocks_with_advancing_timestamps() {
        let (mut sut, ring) = writer_with_ring(1);
        let data: Vec<f32> = (0..(BLOCK_CAPACITY * 2 + 10))
            .map(|i| i as f32 * 1e-4)
            .collect();
        sut.write_interleaved(&data, 1_000_000);
        let blocks = drain_all(&ring);
        let lens: Vec<usize> = blocks.iter().map(AudioBlock::len).collect();
        assert_eq!(lens, vec![BLOCK_CAPACITY, BLOCK_CAPACITY, 10]);
        assert_eq!(
            blocks[1].t_first_ns,
            1_000_000 + frames_to_ns(BLOCK_CAPACITY)
        );
        assert_eq!(blocks[2].samples()[0], data[BLOCK_CAPACITY * 2]);
    }

    #[test]
    fn a_block_never_starts_before_the_previous_one_ended() {
        let (mut sut, ring) = writer_with_ring(1);
        sut.write_interleaved(&[0.0f32; 441], 1_000_000_000);
        // Jitter in the offset estimate would put this callback 1 ms too early.
        sut.write_interleaved(&[0.0f32; 441], 1_009_000_000);
        let blocks = drain_all(&ring);
        assert_eq!(blocks[1].t_first_ns, 1_010_000_000);
    }

    #[test]
    fn a_trailing_partial_frame_is_ignored() {
        let (mut sut, ring) = writer_with_ring(2);
        sut.write_interleaved(&[0.1f32, 0.1, 0.7], 0);
        assert_eq!(drain_all(&ring)[0].len(), 1);
    }

    #[test]
    fn fatal_stream_errors_mark_the_stream_failed_and_xruns_do_not() {
        let sut = StreamHealth::default();
        sut.record(cpal::ErrorKind::Xrun);
        assert!(!sut.failed.load(Ordering::Acquire));
        sut.record(cpal::ErrorKind::DeviceNotAvailable);
        assert!(sut.failed.load(Ordering::Acquire));
        assert_eq!(sut.errors.load(Ordering::Relaxed), 2);
    }
}
