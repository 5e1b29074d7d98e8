//! The converter and the host's capture path: [`RecorderParams`] and [`Recorder`], which turn
//! the analog signal into stamped int16 blocks in a [`BlockRing`], injecting faults on the way.
//!
//! Order, as in the hardware: DC offset → soft knee (tanh above −1 dBFS, optional) → hard clip
//! → int16 rounding (the ADC) → CRC clicks (USB) → dropouts (host xruns: zero-filled gap,
//! dropped samples, repeated block) → the ring. Each block is stamped with the capture time of
//! its first sample and becomes available once its last sample is older than the input latency.

use rand_chacha::ChaCha8Rng;
use shared::config::sim::{FaultSim, MicSim};

use super::fault::{FaultEvent, FaultKind, FaultLog};
use super::stream::{Draw, chance};
use super::timebase::{FS, SUBSTEP_SAMPLES, sample_offset_ns};
use rand::Rng;

const KNEE: f32 = 0.891_250_9;
const FORCED_SLOTS: usize = 8;
const FORCED_DROPOUT_BLOCKS: u32 = 2;
const RING_SECONDS: f64 = 4.0;

/// The recorder's session values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RecorderParams {
    /// DC offset (full scale).
    pub dc_offset: f32,
    /// Soft knee before the hard clip.
    pub soft_knee: bool,
    /// Frames per block.
    pub period: usize,
    /// Dropouts per second.
    pub dropout_per_s: f64,
    /// CRC clicks per second.
    pub crc_per_s: f64,
    /// Session input latency (s).
    pub latency_s: f64,
}

impl RecorderParams {
    /// Session values.
    pub(crate) fn draw(mic: &MicSim, faults: &FaultSim, draw: &mut Draw<'_>) -> Self {
        Self {
            dc_offset: draw.span(mic.dc_offset) as f32,
            soft_knee: mic.soft_knee,
            period: mic.period_frames.max(1) as usize,
            dropout_per_s: draw.span(faults.dropout_per_clip),
            crc_per_s: faults.crc_click_per_clip,
            latency_s: draw.span(mic.latency_ms) * 1e-3,
        }
    }
}

/// Where a delivered block sits and when it was captured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct BlockMeta {
    /// Capture time of its first sample (ns).
    pub t_first_ns: u64,
    /// When it becomes available to the host (ns).
    pub available_ns: u64,
}

/// Fixed-capacity FIFO of equal-length blocks; the oldest is overwritten when full.
#[derive(Debug, Clone)]
pub(crate) struct BlockRing {
    period: usize,
    samples: Vec<f32>,
    meta: Vec<BlockMeta>,
    head: usize,
    len: usize,
    overruns: u64,
}

impl BlockRing {
    fn new(period: usize, capacity_blocks: usize) -> Self {
        Self {
            period,
            samples: vec![0.0; period * capacity_blocks],
            meta: vec![BlockMeta::default(); capacity_blocks],
            head: 0,
            len: 0,
            overruns: 0,
        }
    }

    fn capacity(&self) -> usize {
        self.meta.len()
    }

    fn push(&mut self, meta: BlockMeta, block: &[f32]) {
        let cap = self.capacity();
        if cap == 0 {
            return;
        }
        if self.len == cap {
            self.head = (self.head + 1) % cap;
            self.len -= 1;
            self.overruns += 1;
        }
        let slot = (self.head + self.len) % cap;
        if let Some(m) = self.meta.get_mut(slot) {
            *m = meta;
        }
        let start = slot * self.period;
        if let Some(dst) = self.samples.get_mut(start..start + self.period) {
            dst.copy_from_slice(block);
        }
        self.len += 1;
    }

    /// Removes the oldest block if it is available at `now_ns`, passing it to `take`.
    pub(crate) fn pop_available(
        &mut self,
        now_ns: u64,
        take: &mut dyn FnMut(BlockMeta, &[f32]),
    ) -> bool {
        if self.len == 0 {
            return false;
        }
        let Some(meta) = self.meta.get(self.head).copied() else {
            return false;
        };
        if meta.available_ns > now_ns {
            return false;
        }
        let start = self.head * self.period;
        if let Some(block) = self.samples.get(start..start + self.period) {
            take(meta, block);
        }
        self.head = (self.head + 1) % self.capacity();
        self.len -= 1;
        true
    }

    /// Blocks lost because nobody drained the ring.
    pub(crate) fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Samples the ring can hold.
    pub(crate) fn capacity_samples(&self) -> usize {
        self.samples.len()
    }

    /// Frames per block.
    pub(crate) fn period(&self) -> usize {
        self.period
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Dropout {
    Zero,
    Drop,
    Repeat,
}

impl Dropout {
    fn kind(self) -> FaultKind {
        match self {
            Self::Zero => FaultKind::ZeroFilledGap,
            Self::Drop => FaultKind::DroppedSamples,
            Self::Repeat => FaultKind::RepeatedBlock,
        }
    }
}

/// ADC, USB and host capture path.
#[derive(Debug, Clone)]
pub(crate) struct Recorder {
    params: RecorderParams,
    origin_ns: u64,
    latency_ns: u64,
    block: Vec<f32>,
    previous: Vec<f32>,
    block_first: u64,
    fill: usize,
    dropout: Option<(Dropout, u32)>,
    forced: [Option<(FaultKind, u64)>; FORCED_SLOTS],
    clip_run: Option<(u64, u64)>,
    ring: BlockRing,
    rng: ChaCha8Rng,
}

impl Recorder {
    /// A recorder whose sample 0 is captured at `origin_ns`.
    pub(crate) fn new(params: RecorderParams, origin_ns: u64, rng: ChaCha8Rng) -> Self {
        let period = params.period;
        let capacity = ((RING_SECONDS * FS) as usize).div_ceil(period);
        Self {
            params,
            origin_ns,
            latency_ns: (params.latency_s * 1e9) as u64,
            block: vec![0.0; period],
            previous: vec![0.0; period],
            block_first: 0,
            fill: 0,
            dropout: None,
            forced: [None; FORCED_SLOTS],
            clip_run: None,
            ring: BlockRing::new(period, capacity),
            rng,
        }
    }

    /// Sets this episode's latency and fault stream; a dropout in progress ends.
    pub(crate) fn begin_episode(&mut self, latency_ns: u64, rng: ChaCha8Rng) {
        self.latency_ns = latency_ns;
        self.rng = rng;
        self.dropout = None;
    }

    /// The input latency applied to blocks captured from now on (ns).
    pub(crate) fn latency_ns(&self) -> u64 {
        self.latency_ns
    }

    /// The delivered blocks.
    pub(crate) fn ring(&mut self) -> &mut BlockRing {
        &mut self.ring
    }

    /// Forces `kind` (a dropout or CRC click) in the block holding capture sample `sample`.
    pub(crate) fn force(&mut self, kind: FaultKind, sample: u64) -> bool {
        match self.forced.iter_mut().find(|f| f.is_none()) {
            Some(slot) => {
                *slot = Some((kind, sample));
                true
            }
            None => false,
        }
    }

    fn capture_ns(&self, sample: u64) -> u64 {
        self.origin_ns.saturating_add(sample_offset_ns(sample))
    }

    fn log(&self, log: &mut FaultLog, kind: FaultKind, sample: u64, len: u64) {
        log.push(FaultEvent {
            kind,
            sample,
            t_ns: self.capture_ns(sample),
            len_samples: len,
        });
    }

    /// Converts one substep of analog samples that start at capture sample `first_sample`.
    pub(crate) fn push(
        &mut self,
        first_sample: u64,
        analog: &[f32; SUBSTEP_SAMPLES],
        log: &mut FaultLog,
    ) {
        for (i, &x) in analog.iter().enumerate() {
            let sample = first_sample + i as u64;
            if self.fill == 0 {
                self.block_first = sample;
            }
            let v = x + self.params.dc_offset;
            let over = v.abs() > 1.0;
            if over || self.clip_run.is_some() {
                self.track_clipping(log, over, sample);
            }
            let shaped = if self.params.soft_knee && v.abs() > KNEE {
                v.signum() * (KNEE + (1.0 - KNEE) * libm::tanhf((v.abs() - KNEE) / (1.0 - KNEE)))
            } else {
                v
            };
            let scaled = shaped.clamp(-1.0, 1.0) * 32_768.0;
            // Round half away from zero with a truncating conversion (no libm call per sample).
            let q = ((scaled + 0.5f32.copysign(scaled)) as i32).clamp(-32_768, 32_767);
            if let Some(slot) = self.block.get_mut(self.fill) {
                *slot = q as f32 * (1.0 / 32_768.0);
            }
            self.fill += 1;
            if self.fill == self.params.period {
                self.finish_block(log);
                self.fill = 0;
            }
        }
    }

    /// Extends or closes the current run of overloaded samples.
    fn track_clipping(&mut self, log: &mut FaultLog, over: bool, sample: u64) {
        match (over, self.clip_run) {
            (true, Some((start, len))) => self.clip_run = Some((start, len + 1)),
            (true, None) => self.clip_run = Some((sample, 1)),
            (false, Some((start, len))) => {
                self.log(log, FaultKind::Clipping, start, len);
                self.clip_run = None;
            }
            (false, None) => {}
        }
    }

    /// Takes a forced fault matching `pred` that is due before `end` (late requests apply now).
    fn take_forced(
        &mut self,
        pred: impl Fn(FaultKind) -> bool,
        end: u64,
    ) -> Option<(FaultKind, u64)> {
        let slot = self
            .forced
            .iter_mut()
            .find(|f| f.is_some_and(|(k, s)| pred(k) && s < end))?;
        slot.take()
    }

    fn finish_block(&mut self, log: &mut FaultLog) {
        let period = self.params.period;
        let first = self.block_first;
        let end = first + period as u64;
        let block_s = period as f64 / FS;
        let crc = self.take_forced(|k| k == FaultKind::CrcClick, end);
        let crc_at = match crc {
            Some((_, s)) => Some(s.max(first) - first),
            None if chance(&mut self.rng, self.params.crc_per_s * block_s) => {
                Some(self.rng.random_range(0..period as u64))
            }
            None => None,
        };
        if let Some(offset) = crc_at {
            if let Some(x) = self.block.get_mut(offset as usize) {
                let q = (*x * 32_768.0) as i16;
                *x = f32::from(q ^ 0x4000) / 32_768.0;
            }
            self.log(log, FaultKind::CrcClick, first + offset, 1);
        }
        if self.dropout.is_none() {
            let forced = self.take_forced(
                |k| {
                    matches!(
                        k,
                        FaultKind::ZeroFilledGap
                            | FaultKind::DroppedSamples
                            | FaultKind::RepeatedBlock
                    )
                },
                end,
            );
            let started = match forced {
                Some((FaultKind::ZeroFilledGap, _)) => Some((Dropout::Zero, FORCED_DROPOUT_BLOCKS)),
                Some((FaultKind::DroppedSamples, _)) => {
                    Some((Dropout::Drop, FORCED_DROPOUT_BLOCKS))
                }
                Some(_) => Some((Dropout::Repeat, FORCED_DROPOUT_BLOCKS)),
                None if chance(&mut self.rng, self.params.dropout_per_s * block_s) => {
                    let kind = [Dropout::Zero, Dropout::Drop, Dropout::Repeat]
                        .get(self.rng.random_range(0..3))
                        .copied()
                        .unwrap_or(Dropout::Zero);
                    Some((kind, self.rng.random_range(1..=4)))
                }
                None => None,
            };
            if let Some((kind, blocks)) = started {
                self.log(log, kind.kind(), first, u64::from(blocks) * period as u64);
                self.dropout = Some((kind, blocks));
            }
        }
        let mut deliver = true;
        if let Some((kind, left)) = self.dropout {
            match kind {
                Dropout::Zero => self.block.fill(0.0),
                Dropout::Drop => deliver = false,
                Dropout::Repeat => self.block.copy_from_slice(&self.previous),
            }
            self.dropout = (left > 1).then_some((kind, left - 1));
        }
        if deliver {
            let meta = BlockMeta {
                t_first_ns: self.capture_ns(first),
                available_ns: self.capture_ns(end - 1).saturating_add(self.latency_ns),
            };
            self.ring.push(meta, &self.block);
            self.previous.copy_from_slice(&self.block);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::stream::{Stream, stream_rng};

    fn params() -> RecorderParams {
        RecorderParams {
            dc_offset: 0.0,
            soft_knee: true,
            period: 20,
            dropout_per_s: 0.0,
            crc_per_s: 0.0,
            latency_s: 0.01,
        }
    }

    fn sut() -> Recorder {
        Recorder::new(params(), 1_000, stream_rng(1, Stream::EpisodeFaults, 0))
    }

    fn feed(sut: &mut Recorder, log: &mut FaultLog, substeps: u64, value: f32) {
        for s in 0..substeps {
            sut.push(s * 10, &[value; SUBSTEP_SAMPLES], log);
        }
    }

    fn drain(sut: &mut Recorder, now_ns: u64) -> Vec<(BlockMeta, Vec<f32>)> {
        let mut out = Vec::new();
        while sut
            .ring()
            .pop_available(now_ns, &mut |m, b| out.push((m, b.to_vec())))
        {}
        out
    }

    #[test]
    fn blocks_are_stamped_by_capture_and_held_back_by_the_latency() {
        let mut sut = sut();
        let mut log = FaultLog::with_capacity(8);
        feed(&mut sut, &mut log, 4, 0.25);
        let last_capture = 1_000 + sample_offset_ns(19);
        assert!(drain(&mut sut, last_capture + 9_999_999).is_empty());
        let blocks = drain(&mut sut, last_capture + 10_000_000);
        assert_eq!(blocks.len(), 1);
        assert_eq!(blocks[0].0.t_first_ns, 1_000);
        assert!(blocks[0].1.iter().all(|v| *v == 0.25));
    }

    #[test]
    fn overload_is_limited_clipped_logged_and_quantised() {
        let mut sut = sut();
        let mut log = FaultLog::with_capacity(8);
        feed(&mut sut, &mut log, 2, 3.0);
        feed(&mut sut, &mut log, 2, 0.1);
        let blocks = drain(&mut sut, u64::MAX);
        assert!(
            blocks[0]
                .1
                .iter()
                .all(|v| *v <= 32_767.0 / 32_768.0 && *v > 0.99)
        );
        assert_eq!(log.events()[0].kind, FaultKind::Clipping);
        assert_eq!(log.events()[0].len_samples, 20);
        let q = blocks[1].1[0] * 32_768.0;
        assert_eq!(q, q.round());
    }

    #[test]
    fn a_forced_zero_gap_zeroes_two_blocks() {
        let mut sut = sut();
        let mut log = FaultLog::with_capacity(8);
        assert!(sut.force(FaultKind::ZeroFilledGap, 25));
        feed(&mut sut, &mut log, 10, 0.5);
        let blocks = drain(&mut sut, u64::MAX);
        let zeros: Vec<bool> = blocks
            .iter()
            .map(|(_, b)| b.iter().all(|v| *v == 0.0))
            .collect();
        assert_eq!(zeros, vec![false, true, true, false, false]);
        assert_eq!(log.events()[0].kind, FaultKind::ZeroFilledGap);
        assert_eq!(log.events()[0].sample, 20);
    }

    #[test]
    fn dropped_samples_leave_a_gap_in_capture_times() {
        let mut sut = sut();
        let mut log = FaultLog::with_capacity(8);
        sut.force(FaultKind::DroppedSamples, 0);
        feed(&mut sut, &mut log, 10, 0.5);
        let blocks = drain(&mut sut, u64::MAX);
        assert_eq!(blocks.len(), 3);
        assert_eq!(blocks[0].0.t_first_ns, 1_000 + sample_offset_ns(40));
    }

    #[test]
    fn a_repeated_block_copies_the_previous_one() {
        let mut sut = sut();
        let mut log = FaultLog::with_capacity(8);
        for s in 0..10u64 {
            let v = s as f32 / 100.0;
            if s == 4 {
                sut.force(FaultKind::RepeatedBlock, 40);
            }
            sut.push(s * 10, &[v; SUBSTEP_SAMPLES], &mut log);
        }
        let blocks = drain(&mut sut, u64::MAX);
        assert_eq!(blocks[2].1, blocks[1].1);
        assert_eq!(blocks[3].1, blocks[1].1);
        assert_ne!(blocks[4].1, blocks[1].1);
    }

    #[test]
    fn a_crc_click_flips_one_sample() {
        let mut sut = sut();
        let mut log = FaultLog::with_capacity(8);
        sut.force(FaultKind::CrcClick, 7);
        feed(&mut sut, &mut log, 2, 0.0);
        let blocks = drain(&mut sut, u64::MAX);
        let loud: Vec<usize> = (0..20).filter(|i| blocks[0].1[*i].abs() > 0.4).collect();
        assert_eq!(loud, vec![7]);
        assert_eq!(log.events()[0].sample, 7);
    }

    #[test]
    fn an_undrained_ring_counts_overruns() {
        let mut sut = Recorder::new(params(), 0, stream_rng(1, Stream::EpisodeFaults, 0));
        let mut log = FaultLog::with_capacity(8);
        let cap = sut.ring().capacity() as u64;
        feed(&mut sut, &mut log, cap * 2 + 4, 0.0);
        assert_eq!(sut.ring().overruns(), 2);
    }
}
