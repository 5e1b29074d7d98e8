//! Parity with librosa 0.11 on the golden clips (`../shared/golden`) and the human reference
//! taps (`../shared/refs`), with the tolerances of `librosa-features.md` §9. Without that
//! folder each test skips through `shared::test_support::skip`: on stderr, and as a failure under CI.

use std::path::{Path, PathBuf};

use serde_json::Value;
use shared::features::{ClipAnalyzer, ClipFeatures, Dtw};
use shared::reference::{LengthFit, ReferenceTap};
use shared::wav::load_wav;

const ENV_TOL: f64 = 1e-4;
const ENV_F64_TOL: f64 = 1e-6;
const RMS_DB_TOL: f64 = 1e-4;
const TIME_TOL: f64 = 1e-12;
const DTW_END_TO_END_REL_TOL: f64 = 1e-5;
const DTW_STORED_REL_TOL: f64 = 1e-9;
const DTW_F64_REL_TOL: f64 = 1e-9;

const GOLDEN: [&str; 6] = [
    "single_tap",
    "double_tap",
    "triple_tap",
    "quiet_tap",
    "hum_tap",
    "noise_only",
];
const REFS: [&str; 4] = [
    "human_single_a",
    "human_single_b",
    "human_double_a",
    "human_double_b",
];

fn data_dir() -> Option<PathBuf> {
    let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared"));
    if dir.join("golden").is_dir() && dir.join("refs").is_dir() {
        Some(dir.to_path_buf())
    } else {
        shared::test_support::skip(format_args!(
            "librosa golden data not found at {} (expected golden/ and refs/)",
            dir.display()
        ));
        None
    }
}

/// Every clip as (folder, name).
fn clips() -> Vec<(&'static str, &'static str)> {
    GOLDEN
        .iter()
        .map(|&c| ("golden", c))
        .chain(REFS.iter().map(|&c| ("refs", c)))
        .collect()
}

fn read_json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("float"))
        .collect()
}

fn ints(v: &Value) -> Vec<usize> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_u64().expect("int") as usize)
        .collect()
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn analyze(dir: &Path, folder: &str, clip: &str) -> ClipFeatures {
    let wav = dir.join(folder).join(format!("{clip}.wav"));
    let loaded = load_wav(&wav).unwrap_or_else(|e| panic!("{e}"));
    assert!(
        loaded.notes.is_empty(),
        "{clip}: golden clips are mono 44.1 kHz"
    );
    let mut sut = ClipAnalyzer::new(44_100, loaded.samples.len()).unwrap();
    sut.analyze(&loaded.samples).unwrap()
}

#[test]
fn every_clip_matches_librosa_onsets_envelope_and_rms() {
    let Some(dir) = data_dir() else { return };
    let mut failures = Vec::new();
    let (mut worst_env, mut worst_env64, mut worst_rms, mut worst_time) = (0.0, 0.0, 0.0, 0.0_f64);
    let mut compared = 0;
    for (folder, clip) in clips() {
        let want = read_json(&dir.join(folder).join(format!("{clip}.json")));
        let got = analyze(&dir, folder, clip);
        let env = max_abs_diff(&got.onset_env, &floats(&want["onset_env"]));
        let rms = max_abs_diff(&got.rms_db, &floats(&want["rms_db"]));
        let frames = ints(&want["onset_frames"]);
        let times = floats(&want["onset_times"]);
        let time = if got.onset_times_s.len() == times.len() {
            max_abs_diff(&got.onset_times_s, &times)
        } else {
            f64::INFINITY
        };
        println!(
            "{clip:>15}: onset_env {env:.2e}, rms_db {rms:.2e}, onset_times {time:.2e}, \
             frames {:?} (librosa {frames:?}), beats {}",
            got.onset_frames,
            got.beat_count()
        );
        if let Some(f64_block) = want.get("f64") {
            let env64 = max_abs_diff(&got.onset_env, &floats(&f64_block["onset_env"]));
            worst_env64 = f64::max(worst_env64, env64);
            if env64 > ENV_F64_TOL {
                failures.push(format!("{clip}: f64 onset_env differs by {env64:e}"));
            }
            if ints(&f64_block["onset_frames"]) != got.onset_frames {
                failures.push(format!("{clip}: f64 onset_frames differ"));
            }
        }
        if env > ENV_TOL {
            failures.push(format!("{clip}: onset_env differs by {env:e}"));
        }
        if rms > RMS_DB_TOL {
            failures.push(format!("{clip}: rms_db differs by {rms:e} dB"));
        }
        if got.onset_frames != frames || want["onset_count"].as_u64() != Some(frames.len() as u64) {
            failures.push(format!(
                "{clip}: onset frames {:?} != {frames:?}",
                got.onset_frames
            ));
        }
        if time > TIME_TOL {
            failures.push(format!("{clip}: onset_times differ by {time:e} s"));
        }
        worst_env = f64::max(worst_env, env);
        worst_rms = f64::max(worst_rms, rms);
        worst_time = worst_time.max(time);
        compared += 1;
    }
    println!(
        "compared {compared} clips: worst onset_env {worst_env:.2e}, f64 onset_env \
         {worst_env64:.2e}, rms_db {worst_rms:.2e} dB, onset_times {worst_time:.2e} s"
    );
    assert!(
        failures.is_empty() && compared == 10,
        "{} of {compared} clips compared: {failures:#?}",
        failures.len()
    );
}

#[test]
fn every_pair_matches_librosa_dtw() {
    let Some(dir) = data_dir() else { return };
    let pairs = read_json(&dir.join("golden/pairs.json"));
    let mut sut = Dtw::new(87, 87);
    let mut failures = Vec::new();
    let mut compared = 0;
    let (mut worst_end_to_end, mut worst_f64, mut worst_stored) = (0.0_f64, 0.0_f64, 0.0_f64);
    for pair in pairs["pairs"].as_array().expect("pairs") {
        let names = [&pair["a"], &pair["b"]].map(|v| v.as_str().expect("name").replace(".wav", ""));
        let want_norm = pair["dtw_norm"].as_f64().expect("dtw_norm");
        let want_len = pair["path_length"].as_u64().expect("path_length") as usize;
        let want_cost = pair["cost_end"].as_f64().expect("cost_end");
        let want_path: Vec<(usize, usize)> = pair["path"]
            .as_array()
            .expect("path")
            .iter()
            .map(|c| {
                let c = ints(c);
                (c[0], c[1])
            })
            .collect();

        // End to end: our own envelopes.
        let [a, b] = names.clone().map(|n| analyze(&dir, "golden", &n).onset_env);
        let got = sut.align(&a, &b).unwrap();
        let rel = (got.dtw_norm - want_norm).abs() / want_norm;
        worst_end_to_end = worst_end_to_end.max(rel);
        if rel > DTW_END_TO_END_REL_TOL || got.path_len != want_len {
            failures.push(format!(
                "{names:?}: end to end dtw_norm {} (rel {rel:e}), path {} vs {want_norm}, {want_len}",
                got.dtw_norm, got.path_len
            ));
        }

        // librosa run on float64 samples: our float64 envelopes should match it far closer.
        let want_f64 = pair["f64"]["dtw_norm"].as_f64().expect("f64 dtw_norm");
        let rel_f64 = (got.dtw_norm - want_f64).abs() / want_f64;
        worst_f64 = worst_f64.max(rel_f64);
        if rel_f64 > DTW_F64_REL_TOL
            || Some(got.path_len as u64) != pair["f64"]["path_length"].as_u64()
        {
            failures.push(format!(
                "{names:?}: dtw_norm vs librosa's f64 run, rel {rel_f64:e}"
            ));
        }

        // librosa's stored float32 envelopes: cost within 1e-9 and the exact path.
        let [a, b] = names
            .clone()
            .map(|n| floats(&read_json(&dir.join(format!("golden/{n}.json")))["onset_env"]));
        let got = sut.align(&a, &b).unwrap();
        let rel = (got.cost_end - want_cost).abs() / want_cost;
        worst_stored = worst_stored.max(rel);
        if rel > DTW_STORED_REL_TOL || sut.path() != want_path.as_slice() {
            failures.push(format!(
                "{names:?}: stored envelopes give cost rel {rel:e} or another path"
            ));
        }
        println!(
            "{:>11} vs {:<11}: dtw_norm {:.6} path {} (librosa {want_norm:.6}, {want_len})",
            names[0], names[1], got.dtw_norm, got.path_len
        );
        compared += 1;
    }
    println!(
        "compared {compared} pairs: worst end-to-end dtw_norm rel {worst_end_to_end:.2e} \
         (vs librosa's f64 run {worst_f64:.2e}), stored-envelope cost rel {worst_stored:.2e}"
    );
    assert!(
        failures.is_empty() && compared == 4,
        "{} of {compared} pairs compared: {failures:#?}",
        failures.len()
    );
}

#[test]
fn beat_count_of_every_clip_is_its_number_of_taps() {
    let Some(dir) = data_dir() else { return };
    let expected = [
        ("golden", "single_tap", 1),
        ("golden", "double_tap", 2),
        ("golden", "triple_tap", 3),
        ("golden", "quiet_tap", 1),
        ("golden", "hum_tap", 1),
        ("golden", "noise_only", 0),
        ("refs", "human_single_a", 1),
        ("refs", "human_single_b", 1),
        ("refs", "human_double_a", 2),
        ("refs", "human_double_b", 2),
    ];
    let got: Vec<_> = expected
        .iter()
        .map(|&(folder, clip, _)| (folder, clip, analyze(&dir, folder, clip).beat_count()))
        .collect();
    println!("beat counts of {} clips: {got:?}", got.len());
    assert_eq!(got, expected, "beat counts of {} clips", expected.len());
}

#[test]
fn human_references_precompute_for_a_50_hz_one_second_episode() {
    let Some(dir) = data_dir() else { return };
    for (clip, taps) in [
        ("human_single_a", 1),
        ("human_single_b", 1),
        ("human_double_a", 2),
        ("human_double_b", 2),
    ] {
        let (sut, notes) = ReferenceTap::load(&dir.join(format!("refs/{clip}.wav")), 50, 1.0)
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(notes.is_empty());
        assert_eq!(sut.fit(), LengthFit::Exact);
        assert_eq!(sut.n_steps(), 50);
        assert_eq!(sut.step_onset_env().len(), 50);
        assert_eq!(sut.onset_env().len(), 87);
        assert_eq!(sut.beat_count(), taps, "{clip}");
        // The loudest step holds a tap: far above the room floor of about -60 dBFS.
        let loudest = sut
            .step_level_dbfs()
            .iter()
            .copied()
            .fold(f32::MIN, f32::max);
        assert!(loudest > -30.0, "{clip}: loudest step {loudest} dBFS");
        let env_max = sut.onset_env().iter().copied().fold(0.0, f64::max);
        let step_max = sut.step_onset_env().iter().copied().fold(0.0, f64::max);
        assert_eq!(
            env_max, step_max,
            "{clip}: per-step envelope keeps the peak"
        );
    }
}
