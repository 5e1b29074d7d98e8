//! The project's own human reference taps: [`synthesize`] drives the simulator's acoustic
//! chain the way a fingertip does (no finger, no motor), giving 1 s, 44.1 kHz int16 clips.
//!
//! A human tap here is a short, fast-rising pulse ([`HUMAN_CONTACT_MS`], rise share
//! [`HUMAN_RISE_FRACTION`]) at [`HUMAN_SPEED_M_S`], the fingertip resting on the pad for
//! [`HUMAN_DWELL_S`] (muting the ring) before lifting. The first tap sounds at
//! [`FIRST_ONSET_S`]; a double's second, slightly softer tap follows [`DOUBLE_SPACING_S`]
//! later. Room, microphone, floor and the low bump follow the nominal world
//! (`SimSettings::paper()`); there are no faults. The bundled `references/*.wav` are
//! `rt-controller synthesize-reference --kind single|double --seed 1`; [`synthesize_beats`]
//! plays any beats (`crate::sim::generated`) the same way.

use shared::config::sim::{SimSettings, Span};

use super::acoustics::{AcousticSession, Acoustics, SubstepDrive};
use super::fault::FaultLog;
use super::generated::GeneratedBeat;
use super::recorder::{Recorder, RecorderParams};
use super::stream::{Draw, Stream, stream_rng};
use super::timebase::{FS, SAMPLE_RATE_HZ, SUBSTEP_SAMPLES};
use crate::script::TapKind;

/// Contact time of a human fingertip tap (ms).
pub const HUMAN_CONTACT_MS: f64 = 2.5;
/// Share of the human pulse spent rising.
pub const HUMAN_RISE_FRACTION: f64 = 0.28;
/// Normal fingertip speed of a firm human tap (m/s): the bundled single tap then peaks near
/// -3.7 dBFS at nominal gain, as loud as the real human taps (`../shared/refs`, peaks -1.4 to
/// 0 dBFS) are once their session's hot recorder gain (`sim::episode::CALIBRATION_GAIN_DB`)
/// is taken off.
pub const HUMAN_SPEED_M_S: f64 = 0.62;
/// How long the fingertip rests on the pad after a tap (s).
pub const HUMAN_DWELL_S: f64 = 0.015;
/// When the first tap sounds (s).
pub const FIRST_ONSET_S: f64 = 0.25;
/// Spacing of a double's taps (s).
pub const DOUBLE_SPACING_S: f64 = 0.34;
/// Speed of a double's second tap relative to the first.
pub const SECOND_TAP_SPEED: f64 = 0.9;

/// Int16 samples as floats in [-1, 1), as a WAV reader gives them.
pub fn to_float(samples: &[i16]) -> Vec<f32> {
    samples.iter().map(|&x| f32::from(x) / 32_768.0).collect()
}

/// One second of a synthesised human `kind` tap for `seed`, as int16 samples at 44.1 kHz.
pub fn synthesize(kind: TapKind, seed: u64) -> Vec<i16> {
    synthesize_impacts(&human_taps(kind), seed)
}

/// One second of human taps at `beats`' times and levels for `seed`, as int16 samples at
/// 44.1 kHz. A beat's level is its peak against a firm tap's ([`HUMAN_SPEED_M_S`], the bundled
/// single tap), each beat on its own; a level of 0 is the firm tap itself.
pub fn synthesize_beats(beats: &[GeneratedBeat], seed: u64) -> Vec<i16> {
    let settings = SimSettings::paper();
    let peak_at = |speed: f64| impacts_peak_db(&settings, seed, &[(0.05, speed)], 0.1);
    let firm_db = peak_at(HUMAN_SPEED_M_S);
    let impacts: Vec<(f64, f64)> = beats
        .iter()
        .map(|b| {
            let speed = if b.level_db == 0.0 {
                HUMAN_SPEED_M_S
            } else {
                speed_at_peak(&peak_at, firm_db + b.level_db)
            };
            (b.onset_s, speed)
        })
        .collect();
    synthesize_impacts(&impacts, seed)
}

/// One second of the fingertip `impacts` ((time (s), normal speed (m/s))) in the nominal world
/// for `seed`, as int16 samples at 44.1 kHz.
fn synthesize_impacts(impacts: &[(f64, f64)], seed: u64) -> Vec<i16> {
    let settings = SimSettings::paper();
    let session = human_session(&settings, seed);
    let mut acoustics = Acoustics::new(&settings, &session, seed, 0);
    let mut rng = stream_rng(seed, Stream::SessionFaults, 0);
    let mut params = RecorderParams::draw(
        &settings.mic,
        &settings.faults,
        &mut Draw::new(&mut rng, false),
    );
    params.latency_s = 0.0;
    let mut recorder = Recorder::new(params, 0, stream_rng(seed, Stream::EpisodeFaults, 0));
    let mut log = FaultLog::with_capacity(64);
    let len = SAMPLE_RATE_HZ as usize;
    let mut out = Vec::with_capacity(len + 1024);
    render_human(&mut acoustics, impacts, |first, block| {
        recorder.push(first, block, &mut log);
        while recorder.ring().pop_available(u64::MAX, &mut |_, b| {
            out.extend(b.iter().map(|x| (x * 32_768.0).round() as i16));
        }) {}
        out.len() < len
    });
    out.truncate(len);
    out
}

/// How much louder (dB) the session `seed` of `settings` hears a human single tap than the
/// nominal world (`SimSettings::paper`) where the bundled references were made: its pad's modes, its room and
/// its microphone's gain, distance and tilt, measured on the sound before the converter (so
/// a hot session does not clip the figure). A reference tapped by a person on this session's
/// pad and recorded on its microphone sounds this much louder than the WAV; the finger's own
/// reach (speed, alignment, contact) is not part of it. Transients and the per-episode gain
/// wobble are left out.
pub fn human_tap_level_offset_db(settings: &SimSettings, seed: u64) -> f64 {
    if !settings.draws_rig() {
        return 0.0;
    }
    let mut quiet = settings.clone();
    quiet.ambience.transient_rate_per_s = Span::fixed(0.0);
    quiet.mic.gain_episode_db = 0.0;
    let mut nominal = SimSettings::paper();
    nominal.ambience.transient_rate_per_s = Span::fixed(0.0);
    human_tap_peak_db(&quiet, seed) - human_tap_peak_db(&nominal, seed)
}

/// Peak (dBFS, before the converter) of a human single tap through `settings`' session `seed`.
fn human_tap_peak_db(settings: &SimSettings, seed: u64) -> f64 {
    impacts_peak_db(settings, seed, &human_taps(TapKind::Single), 1.0)
}

/// Peak (dBFS, before the converter) of the fingertip `impacts` through `settings`' session
/// `seed`, over the first `duration_s` seconds.
fn impacts_peak_db(
    settings: &SimSettings,
    seed: u64,
    impacts: &[(f64, f64)],
    duration_s: f64,
) -> f64 {
    let session = human_session(settings, seed);
    let mut acoustics = Acoustics::new(settings, &session, seed, 0);
    let mut peak = 0.0f32;
    let mut rendered = 0u64;
    let samples = (duration_s * FS) as u64;
    render_human(&mut acoustics, impacts, |_, block| {
        peak = block.iter().fold(peak, |m, x| m.max(x.abs()));
        rendered += SUBSTEP_SAMPLES as u64;
        rendered < samples
    });
    20.0 * f64::from(peak.max(f32::MIN_POSITIVE)).log10()
}

/// The fingertip speed (m/s) whose tap peaks at `target_db` by `peak_at` (speed to peak, dB):
/// bisection on the speed's logarithm, to well under 0.1 dB, as contact time and bumps make the
/// peak grow a little faster than the speed's power.
fn speed_at_peak(peak_at: &impl Fn(f64) -> f64, target_db: f64) -> f64 {
    const ITERATIONS: usize = 24;
    let (mut lo, mut hi) = (
        (HUMAN_SPEED_M_S / 1000.0).ln(),
        (HUMAN_SPEED_M_S * 4.0).ln(),
    );
    for _ in 0..ITERATIONS {
        let mid = 0.5 * (lo + hi);
        if peak_at(mid.exp()) < target_db {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (0.5 * (lo + hi)).exp()
}

/// The session `seed` of `settings` with the human fingertip's contact in place of the robot's.
fn human_session(settings: &SimSettings, seed: u64) -> AcousticSession {
    let mut session = AcousticSession::draw(settings, seed);
    let mut contact = session.contact();
    contact.contact_time_s = HUMAN_CONTACT_MS * 1e-3;
    contact.rise_fraction = HUMAN_RISE_FRACTION;
    session.set_contact(contact);
    session
}

/// A human `kind` tap's impacts: (time (s), normal speed (m/s)).
fn human_taps(kind: TapKind) -> Vec<(f64, f64)> {
    match kind {
        TapKind::Single => vec![(FIRST_ONSET_S, HUMAN_SPEED_M_S)],
        TapKind::Double => vec![
            (FIRST_ONSET_S, HUMAN_SPEED_M_S),
            (
                FIRST_ONSET_S + DOUBLE_SPACING_S,
                HUMAN_SPEED_M_S * SECOND_TAP_SPEED,
            ),
        ],
    }
}

/// Drives `acoustics` with the fingertip `taps` (each resting on the pad for
/// [`HUMAN_DWELL_S`]), one substep at a time from sample 0, handing each rendered block to
/// `sink` with its first sample until `sink` returns false.
fn render_human(
    acoustics: &mut Acoustics,
    taps: &[(f64, f64)],
    mut sink: impl FnMut(u64, &[f32; SUBSTEP_SAMPLES]) -> bool,
) {
    let mut block = [0.0f32; SUBSTEP_SAMPLES];
    let mut substep = 0u64;
    loop {
        let first = substep * SUBSTEP_SAMPLES as u64;
        let start = first as f64;
        let end = start + SUBSTEP_SAMPLES as f64;
        let impact = taps
            .iter()
            .map(|(t, v)| (t * FS, *v))
            .find(|(at, _)| (start..end).contains(at))
            .map(|(at, v)| (at - start, v));
        let in_contact = taps.iter().any(|(t, _)| {
            let at = t * FS;
            at <= start && start < at + HUMAN_DWELL_S * FS
        });
        let drive = SubstepDrive {
            impact,
            in_contact,
            ..SubstepDrive::default()
        };
        acoustics.render(first, &drive, &mut block);
        if !sink(first, &block) {
            break;
        }
        substep += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn onsets(x: &[i16]) -> Vec<f64> {
        // Frames of 10 ms whose energy jumps 20 dB over the previous frame.
        let frame = 441;
        let energy: Vec<f64> = x
            .chunks(frame)
            .map(|c| c.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>() + 1.0)
            .collect();
        energy
            .windows(2)
            .enumerate()
            .filter(|(_, w)| w[1] > 100.0 * w[0] && w[1] > 1e9)
            .map(|(i, _)| (i + 1) as f64 * frame as f64 / FS)
            .collect()
    }

    #[test]
    fn a_single_reference_has_one_onset_in_the_human_window() {
        let sut = synthesize(TapKind::Single, 1);
        assert_eq!(sut.len(), 44_100);
        let on = onsets(&sut);
        assert_eq!(on.len(), 1, "{on:?}");
        assert!((0.10..=0.35).contains(&on[0]));
    }

    #[test]
    fn a_double_reference_has_two_onsets_spaced_like_the_human_ones() {
        let on = onsets(&synthesize(TapKind::Double, 1));
        assert_eq!(on.len(), 2, "{on:?}");
        assert!((0.28..=0.40).contains(&(on[1] - on[0])), "{on:?}");
    }

    fn peak_dbfs(x: &[i16]) -> f64 {
        let peak = x
            .iter()
            .map(|v| f64::from(v.unsigned_abs()))
            .fold(1.0, f64::max);
        20.0 * (peak / 32_768.0).log10()
    }

    #[test]
    fn a_generated_triple_sounds_its_three_beats_at_their_times() {
        let beats = [0.2, 0.45, 0.7].map(|onset_s| GeneratedBeat {
            onset_s,
            level_db: -2.0,
        });
        let on = onsets(&synthesize_beats(&beats, 1));
        assert_eq!(on.len(), 3, "{on:?}");
        for (heard, beat) in on.iter().zip(&beats) {
            assert!((heard - beat.onset_s).abs() <= 0.011, "{on:?}");
        }
    }

    #[test]
    fn a_beat_at_level_zero_is_the_bundled_single_tap() {
        let beat = GeneratedBeat {
            onset_s: FIRST_ONSET_S,
            level_db: 0.0,
        };
        assert_eq!(synthesize_beats(&[beat], 2), synthesize(TapKind::Single, 2));
    }

    #[test]
    fn a_beat_six_db_down_peaks_about_six_db_lower() {
        let at = |level_db| {
            peak_dbfs(&synthesize_beats(
                &[GeneratedBeat {
                    onset_s: 0.3,
                    level_db,
                }],
                1,
            ))
        };
        let drop_db = at(0.0) - at(-6.0);
        assert!((drop_db - 6.0).abs() < 0.3, "{drop_db}");
    }

    #[test]
    fn synthesis_is_deterministic_per_seed() {
        assert_eq!(
            synthesize(TapKind::Single, 3),
            synthesize(TapKind::Single, 3)
        );
        assert_ne!(
            synthesize(TapKind::Single, 3),
            synthesize(TapKind::Single, 4)
        );
    }

    #[test]
    fn the_nominal_rig_hears_a_human_tap_at_the_bundled_level() {
        assert_eq!(human_tap_level_offset_db(&SimSettings::paper(), 5), 0.0);
        assert_eq!(human_tap_level_offset_db(&SimSettings::default(), 5), 0.0);
    }

    #[test]
    fn a_randomised_session_moves_the_human_tap_by_its_pad_room_and_microphone() {
        let settings = SimSettings::drawn_rigs();
        let offsets: Vec<f64> = (1..=6)
            .map(|seed| human_tap_level_offset_db(&settings, seed))
            .collect();
        assert!(offsets.iter().all(|o| o.abs() < 20.0), "{offsets:?}");
        assert!(offsets.iter().any(|o| o.abs() > 1.0), "{offsets:?}");
    }

    #[test]
    fn a_hotter_microphone_hears_the_human_tap_that_much_louder() {
        let at_gain = |gain_db: f64| {
            let mut settings = SimSettings::drawn_rigs();
            settings.mic.gain_db = Span::fixed(gain_db);
            human_tap_level_offset_db(&settings, 1)
        };
        let moved_db = at_gain(6.0) - at_gain(0.0);
        // The room floor is added after the gain, so the peak moves by a hair less.
        assert!((moved_db - 6.0).abs() < 0.05, "{moved_db}");
    }
}
