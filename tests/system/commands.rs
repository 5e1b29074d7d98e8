//! The `tap` and `train` command lines of the real binary: `tap --json` ends with the summary
//! object, `--save-wav` writes the clips, and missing files and bad flags are clear errors.

use std::path::Path;
use std::process::{Command, Output};

use integration_tests::{controller_binary, learner_binary, train_one_episode, unique_prefix};
use rt_controller::training::setup::initial_layout;
use rt_controller::warm_start::RigFit;
use shared::config::Settings;
use shared::policy::{PolicyFile, PolicyWeights};
use shared::provenance::Provenance;

const REFERENCE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../references/single_tap.wav");

fn run(args: &[&str]) -> Output {
    Command::new(controller_binary())
        .args(args)
        .output()
        .expect("running rt-controller")
}

fn stderr(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// The JSON object `tap --json` prints as its last line on stdout.
fn summary_json(output: &Output) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&output.stdout);
    serde_json::from_str(stdout.lines().last().expect("a last line")).unwrap()
}

/// What [`policy_file`] records as its writer.
fn provenance() -> Provenance {
    Provenance::of_this_build("learner", "[ppo]\nseed = 11\n", 11)
}

/// A policy file of fresh weights for the default settings, written by [`provenance`].
fn policy_file(dir: &Path) -> String {
    let path = dir.join("policy.bin");
    PolicyFile {
        weights_version: 3,
        weights: PolicyWeights::initial(initial_layout(&Settings::default()), 4).unwrap(),
        training_rig_seed: None,
        provenance: Some(provenance()),
        trained_on: None,
    }
    .save(&path)
    .unwrap();
    path.display().to_string()
}

#[test]
fn tap_with_json_prints_the_six_means_as_its_last_line_and_saves_the_clips() {
    let dir = tempfile::tempdir().unwrap();
    let policy = policy_file(dir.path());
    let wavs = dir.path().join("clips");
    let wavs_arg = wavs.display().to_string();
    let rows = dir.path().join("eval.jsonl");
    let rows_arg = rows.display().to_string();
    let output = run(&[
        "tap",
        "--policy",
        &policy,
        "--reference",
        REFERENCE,
        "--episodes",
        "2",
        "--json",
        "--save-wav",
        &wavs_arg,
        "--jsonl",
        &rows_arg,
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let value = summary_json(&output);
    let mut keys: Vec<&str> = value
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    keys.sort_unstable();
    assert_eq!(
        keys,
        [
            "attack_error_ms",
            "beat_count_accuracy",
            "dtw_norm",
            "onset_error_ms",
            "peak_error_db",
            "success_rate"
        ]
    );
    for key in ["success_rate", "beat_count_accuracy"] {
        let share = value[key].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&share), "{key} = {share}");
    }
    assert!(value["dtw_norm"].as_f64().unwrap() >= 0.0);
    // So did the policy's origin, naming the code, settings and seed that wrote it.
    assert!(
        stderr(&output).lines().any(|l| l
            == format!(
                "policy {policy}: version 3, trained on no simulated rig, written by {}",
                provenance()
            )),
        "{}",
        stderr(&output)
    );
    // The episode lines went to stderr, one per episode.
    assert_eq!(
        stderr(&output)
            .lines()
            .filter(|l| l.starts_with("episode "))
            .count(),
        2
    );
    // Episode 0 is the probe that finds the pad; the two evaluation episodes follow it.
    for episode in ["episode-001.wav", "episode-002.wav"] {
        let reader = hound::WavReader::open(wavs.join(episode)).unwrap();
        assert_eq!(reader.spec().sample_rate, 44_100);
        assert_eq!(reader.len(), 44_100);
    }
    let text = std::fs::read_to_string(&rows).unwrap();
    let episodes: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(episodes.len(), 2);
    for row in &episodes {
        assert!(row["success"].is_boolean(), "{row}");
        assert!(row["dtw_norm"].as_f64().unwrap() >= 0.0, "{row}");
    }
}

/// Least success of the shipped generalist on the bundled single tap, over
/// [`GENERALIST_EPISODES`] deterministic episodes on fresh noise: below what it measured when
/// it was shipped (policies/README.md), so only a policy that no longer plays the tap fails.
const GENERALIST_SUCCESS_MIN: f64 = 0.5;

/// Episodes the shipped generalist plays in its test.
const GENERALIST_EPISODES: &str = "20";

#[test]
fn the_shipped_generalist_has_the_default_presets_policy_layout() {
    let file = PolicyFile::from_bytes(rt_controller::cli::tap::SHIPPED_GENERALIST).unwrap();
    assert_eq!(
        file.weights.layout(),
        &initial_layout(&Settings::default()),
        "policies/generalist.bin no longer fits the default preset's layout: train it again \
         with scripts/train-generalist"
    );
}

#[test]
fn tap_without_a_policy_plays_the_shipped_generalist_and_it_taps_the_bundled_single_tap() {
    let output = run(&[
        "tap",
        "--reference",
        REFERENCE,
        "--episodes",
        GENERALIST_EPISODES,
        "--json",
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    // It loaded under the current layout, and says which policy it plays.
    assert!(
        stderr(&output)
            .lines()
            .any(|l| l.starts_with("policy the shipped generalist (policies/generalist.bin): ")),
        "{}",
        stderr(&output)
    );
    let value = summary_json(&output);
    let success = value["success_rate"].as_f64().unwrap();
    assert!(
        success >= GENERALIST_SUCCESS_MIN,
        "the shipped generalist matched the bundled single tap in {success:.2} of its \
         episodes, below {GENERALIST_SUCCESS_MIN}: {value}"
    );
}

#[test]
fn tap_fine_tunes_the_policy_on_the_reference_first_and_judges_the_clone() {
    let dir = tempfile::tempdir().unwrap();
    let policy = policy_file(dir.path());
    let run_dir = dir.path().join("fine-tune");
    let output = fine_tune_on_the_bundled_single(&policy, &run_dir, "2", &[]);
    let value = summary_json(&output);
    // Every episode of the fine-tune counted; the learner's clone played some and is judged.
    let fine_tune = &value["fine_tune"];
    assert_eq!(fine_tune["episodes"], 20, "{value}");
    assert!(
        fine_tune["policy_episodes"].as_u64().unwrap() >= 1,
        "{value}"
    );
    assert!(fine_tune["policy_version"].as_u64().unwrap() > 3, "{value}");
    let tuned = PolicyFile::load(run_dir.join("learner").join("policy.bin")).unwrap();
    assert_eq!(
        Some(tuned.weights_version),
        fine_tune["policy_version"].as_u64()
    );
    assert!(
        stderr(&output).lines().any(|l| l.contains("policy v")
            && l.ends_with(&format!("policy v{}", tuned.weights_version))),
        "the judged episodes are the clone's: {}",
        stderr(&output)
    );
    assert!(run_dir.join("controller").join("episodes.log").exists());
    // The policy played labelled episodes before the demonstrations, and the learner got them.
    assert!(
        stderr(&output).contains("episodes labelled by the script"),
        "{}",
        stderr(&output)
    );
    let learned = std::fs::read_to_string(run_dir.join("learner").join("episodes.csv")).unwrap();
    assert!(learned.contains(",labelled,"), "{learned}");
}

/// Runs `tap --fine-tune 20` of `policy` on the bundled single tap into `run_dir`, then
/// `episodes` judged episodes, with `extra` options and `--json`; checks that it succeeded.
fn fine_tune_on_the_bundled_single(
    policy: &str,
    run_dir: &Path,
    episodes: &str,
    extra: &[&str],
) -> Output {
    let run_dir = run_dir.display().to_string();
    let learner = learner_binary().display().to_string();
    let base = [
        "tap",
        "--policy",
        policy,
        "--reference",
        REFERENCE,
        "--episodes",
        episodes,
        "--fine-tune",
        "20",
        "--run-dir",
        &run_dir,
        "--learner",
        &learner,
        "--json",
    ];
    let output = run(&base.iter().chain(extra).copied().collect::<Vec<_>>());
    assert!(output.status.success(), "{}", stderr(&output));
    output
}

/// The probes a fine-tune's warm start played, from its `calibrated after N probes` line.
fn calibration_probes(output: &Output) -> usize {
    let text = stderr(output);
    let line = text
        .lines()
        .find(|l| l.contains("warm start: calibrated after "))
        .unwrap_or_else(|| panic!("no finished calibration: {text}"));
    line.split("calibrated after ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no probe count in {line}"))
}

#[test]
fn a_second_fine_tune_on_the_rig_starts_from_the_first_ones_rig_fit_and_probes_less() {
    let dir = tempfile::tempdir().unwrap();
    let policy = policy_file(dir.path());
    let fine_tune = |run_dir: &Path, extra: &[&str]| {
        fine_tune_on_the_bundled_single(&policy, run_dir, "1", extra)
    };
    let first_dir = dir.path().join("first");
    let first = fine_tune(&first_dir, &["--fine-tune-labelled", "0"]);
    // The finished calibration wrote the rig's models.
    let fit_path = first_dir.join("controller").join("rig-fit.toml");
    let fit = rt_controller::warm_start::RigFit::load(&fit_path).unwrap();
    assert!(
        fit.level_slope_db_per_decade > 0.0 && fit.travel_rad > 0.0,
        "{fit:?}"
    );
    // From them, the slope probes are skipped: fewer probes to a finished calibration.
    let fit_arg = fit_path.display().to_string();
    let second = fine_tune(
        &dir.path().join("second"),
        &["--rig-fit", &fit_arg, "--fine-tune-labelled", "0"],
    );
    let (before, after) = (calibration_probes(&first), calibration_probes(&second));
    assert!(
        after < before,
        "{after} probes from the fit, {before} without"
    );
}

/// Least success of the plan a measured rig fit gives the bundled single tap, played with no
/// episode on it first, over [`GENERALIST_EPISODES`] episodes: the shipped generalist's bound.
/// It matched 20 of 20 on the nominal rig when it was set.
const PLAN_SUCCESS_MIN: f64 = GENERALIST_SUCCESS_MIN;

#[test]
fn a_plan_offset_tap_plays_the_plan_of_a_rig_fit_follows_a_moved_rig_and_fine_tunes_by_probes() {
    let dir = tempfile::tempdir().unwrap();
    let policy = policy_file(dir.path());
    // The rig's fit, measured by a calibration on it.
    let calibration = dir.path().join("calibration");
    fine_tune_on_the_bundled_single(&policy, &calibration, "1", &["--fine-tune-labelled", "0"]);
    let fit = calibration.join("controller").join("rig-fit.toml");
    let fit = fit.display().to_string();
    let tap_episodes = |episodes: &str, extra: &[&str]| {
        let base = [
            "tap",
            "--preset",
            "plan-offset",
            "--reference",
            REFERENCE,
            "--episodes",
            episodes,
            "--json",
        ];
        run(&[&base[..], extra].concat())
    };
    let tap = |extra: &[&str]| tap_episodes(GENERALIST_EPISODES, extra);
    let unfit = tap(&[]);
    assert!(!unfit.status.success());
    assert!(stderr(&unfit).contains("--rig-fit"), "{}", stderr(&unfit));
    // No policy file: the untrained policy of offsets, all 0, plays the plan.
    let planned = tap(&["--rig-fit", &fit]);
    assert!(planned.status.success(), "{}", stderr(&planned));
    assert!(
        stderr(&planned)
            .lines()
            .any(|l| l.starts_with("policy the untrained plan-offset policy (every offset 0): ")),
        "{}",
        stderr(&planned)
    );
    let value = summary_json(&planned);
    let success = value["success_rate"].as_f64().unwrap();
    assert!(
        success >= PLAN_SUCCESS_MIN,
        "the plan matched the bundled single tap in {success:.2} of its episodes: {value}"
    );
    // A rig that moved since its fit: its strokes sound 15 ms later than the fit says. The plan
    // as fitted misses every time; following the rig, it matches again after the first miss.
    let mut moved = RigFit::load(Path::new(&fit)).unwrap();
    moved.lag_s -= 0.015;
    let moved_path = dir.path().join("moved-rig-fit.toml");
    moved.save(&moved_path).unwrap();
    let moved_arg = moved_path.display().to_string();
    let rows = dir.path().join("moved.jsonl");
    let rows_arg = rows.display().to_string();
    let successes = |extra: &[&str]| {
        let output = tap_episodes(
            "8",
            &[&["--rig-fit", &moved_arg, "--jsonl", &rows_arg][..], extra].concat(),
        );
        assert!(output.status.success(), "{}", stderr(&output));
        std::fs::read_to_string(&rows)
            .unwrap()
            .lines()
            .map(|line| {
                let row: serde_json::Value = serde_json::from_str(line).unwrap();
                row["success"].as_bool().unwrap()
            })
            .collect::<Vec<_>>()
    };
    let fixed = successes(&[]);
    assert_eq!(fixed, [false; 8], "the moved rig matched its old plan");
    let tracked = successes(&["--track-plan"]);
    assert!(
        !tracked[0],
        "the first episode plays the plan as given: {tracked:?}"
    );
    assert!(
        tracked[3..].iter().all(|&s| s),
        "the plan did not follow the moved rig: {tracked:?}"
    );
    let untracked = run(&["tap", "--reference", REFERENCE, "--track-plan"]);
    assert!(!untracked.status.success());
    assert!(
        stderr(&untracked).contains("--preset plan-offset"),
        "{}",
        stderr(&untracked)
    );
    // Its fine-tune fits the plan with probes alone: no learner, no episode of the policy.
    let tuned = tap(&["--rig-fit", &fit, "--fine-tune", "4"]);
    assert!(tuned.status.success(), "{}", stderr(&tuned));
    let value = summary_json(&tuned);
    let fine_tune = &value["fine_tune"];
    let probes = fine_tune["plan"]["probes"].as_u64().unwrap();
    assert!((1..=4).contains(&probes), "{value}");
    assert_eq!(fine_tune["episodes"].as_u64(), Some(probes), "{value}");
    assert_eq!(fine_tune["policy_episodes"], 0, "{value}");
    assert_eq!(fine_tune["plan"]["starts_s"].as_array().unwrap().len(), 1);
    assert!(
        stderr(&tuned).contains("plan fine-tune: probe 1: "),
        "{}",
        stderr(&tuned)
    );
}

#[test]
fn train_across_references_with_a_held_out_check_plays_both_and_writes_the_checks_rows() {
    let dir = tempfile::tempdir().unwrap();
    let held_out = dir.path().join("held-out-triple.wav");
    let held_out_arg = held_out.display().to_string();
    let synthesized = run(&[
        "synthesize-reference",
        "--times",
        "0.25,0.5,0.75",
        "--out",
        &held_out_arg,
    ]);
    assert!(synthesized.status.success(), "{}", stderr(&synthesized));
    let run_dir = dir.path().join("run");
    let run_dir_arg = run_dir.display().to_string();
    let double = concat!(env!("CARGO_MANIFEST_DIR"), "/../references/double_tap.wav");
    let prefix = unique_prefix("across");
    let output = run(&[
        "train",
        "--references",
        REFERENCE,
        double,
        "--policy",
        &policy_file(dir.path()),
        "--held-out-references",
        &held_out_arg,
        "--held-out-episodes",
        "1",
        "--episodes",
        "3",
        "--run-dir",
        &run_dir_arg,
        "--prefix",
        &prefix,
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let stdout = String::from_utf8_lossy(&output.stdout);
    for expected in [
        "and 1 more (reference-1.wav",
        "held-out check: 1 references, 1 episodes each, every 5 policy versions",
        "held-out check, policy version 3 after 1 episodes: success",
    ] {
        assert!(
            stdout.contains(expected),
            "missing {expected:?} in\n{stdout}"
        );
    }
    let rows = std::fs::read_to_string(run_dir.join("held-out.csv")).unwrap();
    assert_eq!(rows.lines().count(), 2, "{rows}");
    assert!(rows.contains("1,3,held-out-triple.wav,3,1,"), "{rows}");
    assert!(run_dir.join("reference-1.wav").exists());
}

#[test]
fn tap_without_a_policy_file_says_which_file_is_missing() {
    let output = run(&[
        "tap",
        "--policy",
        "/nonexistent/policy.bin",
        "--reference",
        REFERENCE,
    ]);
    assert_eq!(output.status.code(), Some(1));
    assert!(
        stderr(&output).contains("/nonexistent/policy.bin does not exist"),
        "{}",
        stderr(&output)
    );
}

#[test]
fn tap_with_a_policy_for_other_settings_names_the_observation_settings() {
    let dir = tempfile::tempdir().unwrap();
    let policy = policy_file(dir.path());
    let output = run(&[
        "tap",
        "--policy",
        &policy,
        "--reference",
        REFERENCE,
        "--preset",
        "paper",
    ]);
    assert_eq!(output.status.code(), Some(1));
    let message = stderr(&output);
    assert!(
        message.contains("takes 20 observation entries"),
        "{message}"
    );
    assert!(message.contains("observation.mode"), "{message}");
}

#[test]
fn train_with_a_missing_reference_says_which_file_is_missing() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().display().to_string();
    let prefix = unique_prefix("train-missing-reference");
    let output = run(&[
        "train",
        "--episodes",
        "1",
        "--reference",
        "/nonexistent/tap.wav",
        "--run-dir",
        &run_dir,
        "--prefix",
        &prefix,
    ]);
    assert_eq!(output.status.code(), Some(1));
    assert!(
        stderr(&output).contains("/nonexistent/tap.wav does not exist"),
        "{}",
        stderr(&output)
    );
}

#[test]
fn bad_flags_are_refused_with_usage_errors() {
    let cases: [&[&str]; 4] = [
        &["train", "--episodes", "0"],
        &["train", "--hand", "usb:/dev/ttyUSB0"],
        &["train", "--audio", "cpal:"],
        &["tap"],
    ];
    for args in cases {
        let output = run(args);
        assert_eq!(
            output.status.code(),
            Some(2),
            "{args:?}: {}",
            stderr(&output)
        );
        assert!(stderr(&output).contains("error:"), "{args:?}");
    }
}

#[test]
fn a_settings_file_with_a_bad_value_names_the_file_and_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("bad.toml");
    std::fs::write(&config, "[control]\ncontrol_hz = 0\n").unwrap();
    let output = train_one_episode(&config, &dir.path().join("run"), &[]);
    assert_eq!(output.status.code(), Some(1));
    let message = stderr(&output);
    assert!(message.contains("bad.toml"), "{message}");
    assert!(message.contains("control.control_hz"), "{message}");
}

#[test]
fn a_settings_file_whose_base_is_not_the_preset_given_is_refused_naming_both() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("mine.toml");
    std::fs::write(&config, "base = \"paper\"\n[control]\ncontrol_hz = 50\n").unwrap();
    let output = train_one_episode(&config, &dir.path().join("run"), &["--preset", "default"]);
    assert_eq!(output.status.code(), Some(1), "{}", stderr(&output));
    let message = stderr(&output);
    assert!(message.contains("mine.toml"), "{message}");
    assert!(message.contains("base = \"paper\""), "{message}");
    assert!(message.contains("--preset default"), "{message}");
}

#[test]
fn train_from_a_policy_of_another_hidden_size_or_activation_is_refused_naming_both_layouts() {
    let dir = tempfile::tempdir().unwrap();
    let policy = policy_file(dir.path());
    let trained = initial_layout(&Settings::default());
    for (name, ppo) in [
        ("hidden", "hidden = [64, 64]"),
        ("activation", "activation = \"relu\""),
    ] {
        let config = dir.path().join(format!("{name}.toml"));
        std::fs::write(
            &config,
            format!("[warm_start]\nenabled = false\n[ppo]\n{ppo}\n"),
        )
        .unwrap();
        let settings = Settings::load(&config).unwrap();
        let prefix = unique_prefix(&format!("layout-{name}"));
        let output = train_one_episode(
            &config,
            &dir.path().join(format!("run-{name}")),
            &["--policy", &policy, "--prefix", &prefix],
        );
        let message = stderr(&output);
        assert_eq!(output.status.code(), Some(1), "{name}: {message}");
        assert!(message.contains(&trained.to_string()), "{name}: {message}");
        assert!(
            message.contains(&initial_layout(&settings).to_string()),
            "{name}: {message}"
        );
    }
}

#[test]
fn tap_with_wait_key_plays_one_episode_per_enter_and_stops_at_the_end_of_input() {
    use std::io::Write;
    use std::process::Stdio;

    let dir = tempfile::tempdir().unwrap();
    let policy = policy_file(dir.path());
    let mut child = Command::new(controller_binary())
        .args(["tap", "--policy", &policy, "--reference", REFERENCE])
        .args(["--episodes", "3", "--wait-key"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(b"\n").unwrap();
    let output = child.wait_with_output().unwrap();
    assert!(output.status.success(), "{}", stderr(&output));
    let stdout = String::from_utf8_lossy(&output.stdout);
    let episodes = stdout.lines().filter(|l| l.starts_with("episode ")).count();
    assert_eq!(episodes, 1, "{stdout}");
    assert!(
        stdout
            .lines()
            .last()
            .unwrap()
            .starts_with("training rig, 1 episodes:"),
        "{stdout}"
    );
    assert_eq!(
        stderr(&output)
            .lines()
            .filter(|l| l.starts_with("press Enter"))
            .count(),
        2
    );
}
