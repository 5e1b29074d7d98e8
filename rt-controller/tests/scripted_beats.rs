//! The beat count (`shared::features::BeatCounter` through `ClipAnalyzer`) of the simulator's
//! scripted taps (`record_scripted`), over 20 seeds at 3, 5, 7 and 8 rad/s, single and double:
//!
//! - in the nominal world every clip counts exactly its scripted taps, each beat beside its
//!   impact;
//! - in the randomised world every clip counts its audible impacts, the simulator's ground
//!   truth. That is the scripted number except where the open-loop script misses a far pad
//!   (fewer impacts, and so fewer beats). Clips with an external sound in the room (a door, a
//!   voice, a click, a phone buzz) are left out: such a sound is a real attack, often as loud as
//!   a soft tap, and the count rightly sees it.
//!
//! A sweep of 320 episodes: part of the long suite (`scripts/learning-benchmark --long-suite`),
//! not of CI.

use rt_controller::script::TapKind;
use rt_controller::sim::episode::record_scripted;
use rt_controller::sim::{FaultKind, ImpactEvent, SAMPLE_RATE_HZ};
use shared::config::sim::SimSettings;
use shared::features::ClipAnalyzer;

const SEEDS: u64 = 20;
const SPEEDS_RAD_S: [f64; 4] = [3.0, 5.0, 7.0, 8.0];
/// Impacts closer than this are one tap: librosa cannot separate them (the simulator's
/// micro-bounce re-hits come within 11 ms of the impact).
const SAME_TAP_S: f64 = 0.03;
/// How far a beat (its onset frame's time) may lie from its impact: 3 frames. A frame's
/// 2048-sample window reaches 23 ms either side of its centre, so librosa may flag a frame
/// before the impact lands at its centre, and frames fall 11.6 ms apart (the sweep's beats lie
/// 27 ms before to 19 ms after their impacts).
const BEAT_TO_IMPACT_S: f64 = 0.035;

/// One recorded scripted episode and what the beat count made of it.
#[derive(Debug)]
struct Clip {
    kind: TapKind,
    speed_rad_s: f64,
    seed: u64,
    /// Taps in the script.
    scripted: usize,
    /// Start times of the audible taps, from the simulator's impacts (s).
    taps_s: Vec<f64>,
    /// The beats counted (s).
    beats_s: Vec<f64>,
    /// Whether the fault log holds an external sound.
    external_sound: bool,
}

impl Clip {
    fn counts_its_taps(&self) -> bool {
        self.beats_s.len() == self.taps_s.len()
            && self
                .beats_s
                .iter()
                .zip(&self.taps_s)
                .all(|(beat, tap)| (beat - tap).abs() <= BEAT_TO_IMPACT_S)
    }
}

/// Start times of the taps among `impacts`, re-hits within [`SAME_TAP_S`] merged (s).
fn taps_s(impacts: &[ImpactEvent]) -> Vec<f64> {
    let mut taps: Vec<f64> = Vec::new();
    let mut last_s = f64::NEG_INFINITY;
    for impact in impacts {
        let t_s = impact.sample as f64 / f64::from(SAMPLE_RATE_HZ);
        if t_s - last_s >= SAME_TAP_S {
            taps.push(t_s);
        }
        last_s = t_s;
    }
    taps
}

/// Every scripted clip of the sweep in the world of `settings`.
fn sweep(settings: &SimSettings) -> Vec<Clip> {
    let mut analyzer = ClipAnalyzer::new(SAMPLE_RATE_HZ, SAMPLE_RATE_HZ as usize).unwrap();
    let mut clips = Vec::new();
    for speed_rad_s in SPEEDS_RAD_S {
        for (kind, scripted) in [(TapKind::Single, 1), (TapKind::Double, 2)] {
            for seed in 0..SEEDS {
                let (recording, rig) = record_scripted(settings, seed, kind, speed_rad_s).unwrap();
                assert_eq!(recording.t_start_ns, 0, "impacts are counted from sample 0");
                let features = analyzer.analyze(&recording.samples).unwrap();
                let external_sound = rig
                    .world
                    .fault_log()
                    .iter()
                    .any(|e| matches!(e.kind, FaultKind::Transient(_)));
                clips.push(Clip {
                    kind,
                    speed_rad_s,
                    seed,
                    scripted,
                    taps_s: taps_s(&rig.world.impacts()),
                    beats_s: features.beat_times_s,
                    external_sound,
                });
            }
        }
    }
    clips
}

#[test]
#[ignore = "long suite: scripts/learning-benchmark --long-suite"]
fn nominal_world_counts_every_scripted_tap_beside_its_impact() {
    let clips = sweep(&SimSettings::paper());
    let wrong: Vec<&Clip> = clips
        .iter()
        .filter(|c| c.taps_s.len() != c.scripted || !c.counts_its_taps())
        .collect();
    println!(
        "nominal world: {} of {} clips wrong",
        wrong.len(),
        clips.len()
    );
    assert_eq!(clips.len(), 160);
    assert!(wrong.is_empty(), "{wrong:#?}");
}

#[test]
#[ignore = "long suite: scripts/learning-benchmark --long-suite"]
fn randomised_world_counts_one_beat_per_audible_tap() {
    let clips = sweep(&SimSettings::drawn_rigs());
    let (external, judged): (Vec<&Clip>, Vec<&Clip>) = clips.iter().partition(|c| c.external_sound);
    let wrong: Vec<&Clip> = judged
        .iter()
        .copied()
        .filter(|c| !c.counts_its_taps())
        .collect();
    let missed: Vec<&Clip> = judged
        .iter()
        .copied()
        .filter(|c| c.taps_s.len() != c.scripted)
        .collect();
    let external_miscounted = external.iter().filter(|c| !c.counts_its_taps()).count();
    println!(
        "randomised world: {} clips; {} with an external sound left out ({} of them miscounted); \
         {} judged, {} wrong; {} where the script missed the pad: {:?}",
        clips.len(),
        external.len(),
        external_miscounted,
        judged.len(),
        wrong.len(),
        missed.len(),
        missed
            .iter()
            .map(|c| (
                c.kind,
                c.speed_rad_s,
                c.seed,
                c.taps_s.len(),
                c.beats_s.len()
            ))
            .collect::<Vec<_>>(),
    );
    assert!(wrong.is_empty(), "{wrong:#?}");
    // The sweep must mostly exercise the scripted counts, not the exceptions.
    let as_scripted = judged.len() - missed.len();
    assert!(
        as_scripted * 10 >= clips.len() * 9,
        "only {as_scripted} of {} clips count their scripted taps",
        clips.len()
    );
}
