//! A real cpal ALSA capture stream without a sound card. ALSA's `file` plugin feeds a capture
//! PCM (`tapfile`) from a raw S16_LE file with known content, defined in an `.asoundrc` under a
//! temporary `HOME`. libasound reads its configuration once per process, so each test runs the
//! `capture-probe` binary as a child with that `HOME`; the user's own ALSA configuration is
//! never touched.
//!
//! The `file` plugin's `null` slave gives no real-time pacing, so these tests check content,
//! format choice and timestamps, not timing. A machine without ALSA's configuration skips them
//! through `shared::test_support::skip` (a failure under CI, which always has it).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rt_controller::clock::MonotonicClock;
use tempfile::TempDir;

const PROBE: &str = env!("CARGO_BIN_EXE_capture-probe");
const ALSA_CONF: &str = "/usr/share/alsa/alsa.conf";
const RATE_HZ: u32 = 44_100;

/// A temporary `HOME` whose `.asoundrc` defines `pcm.tapfile`, and the samples it plays.
struct TapFileHome {
    dir: TempDir,
    samples: Vec<i16>,
}

/// One second of a 440 Hz tone with a sample-index ramp on top, so no two periods are equal.
fn known_samples() -> Vec<i16> {
    (0..RATE_HZ as usize)
        .map(|i| {
            let t = i as f64 / f64::from(RATE_HZ);
            let tone = 0.6 * (2.0 * std::f64::consts::PI * 440.0 * t).sin();
            (tone * 32767.0).round() as i16 + (i % 97) as i16
        })
        .collect()
}

impl TapFileHome {
    /// `None` when this machine has no ALSA configuration, after [`shared::test_support::skip`] said
    /// so (a failure under CI).
    fn prepare() -> Option<Self> {
        if !Path::new(ALSA_CONF).exists() {
            shared::test_support::skip(format_args!(
                "{ALSA_CONF} is missing, so libasound cannot load any PCM here"
            ));
            return None;
        }
        let dir = tempfile::tempdir().expect("temp dir");
        let samples = known_samples();
        let raw: Vec<u8> = samples.iter().flat_map(|s| s.to_le_bytes()).collect();
        let raw_path = dir.path().join("input.raw");
        std::fs::write(&raw_path, raw).expect("writing the raw input");
        let asoundrc = format!(
            "pcm.tapfile {{\n    type file\n    slave.pcm \"null\"\n    file \"/dev/null\"\n    \
             infile \"{}\"\n    format \"raw\"\n}}\n",
            raw_path.display()
        );
        std::fs::write(dir.path().join(".asoundrc"), asoundrc).expect("writing .asoundrc");
        Some(Self { dir, samples })
    }

    fn probe(&self, args: &[&str]) -> Output {
        let output = Command::new(PROBE)
            .args(args)
            .env("HOME", self.dir.path())
            .env_remove("ALSA_CONFIG_PATH")
            .env_remove("XDG_CONFIG_HOME")
            .output()
            .expect("running capture-probe");
        println!(
            "capture-probe {args:?} stderr:\n{}",
            String::from_utf8_lossy(&output.stderr)
        );
        output
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }
}

fn stdout_json(output: &Output) -> serde_json::Value {
    assert!(
        output.status.success(),
        "capture-probe failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).expect("capture-probe prints JSON")
}

fn as_u64s(value: &serde_json::Value) -> Vec<u64> {
    value
        .as_array()
        .expect("array")
        .iter()
        .map(|v| v.as_u64().expect("u64"))
        .collect()
}

#[test]
fn cpal_capture_delivers_the_files_samples_in_order_on_the_controller_clock() {
    let Some(home) = TapFileHome::prepare() else {
        return;
    };
    const COUNT: usize = 22_050;
    let before_ns = MonotonicClock::read_ns();
    let output = home.probe(&[
        "samples",
        "--device",
        "tapfile",
        "--count",
        &COUNT.to_string(),
    ]);
    let after_ns = MonotonicClock::read_ns();
    let json = stdout_json(&output);

    assert!(
        json["device"].as_str().unwrap().contains("tapfile"),
        "{}",
        json["device"]
    );
    assert_eq!(json["channels"], 1);
    assert_eq!(json["sample_format"], "i16");
    let samples: Vec<i16> = json["samples"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_i64().unwrap() as i16)
        .collect();
    assert_eq!(samples.len(), COUNT);
    let first_mismatch = samples.iter().zip(&home.samples).position(|(a, b)| a != b);
    assert_eq!(
        first_mismatch, None,
        "captured samples differ from the file"
    );

    let starts = as_u64s(&json["block_t_first_ns"]);
    let lens = as_u64s(&json["block_lens"]);
    assert!(
        starts.len() > 1,
        "expected several blocks, got {}",
        starts.len()
    );
    // Capture times are on CLOCK_MONOTONIC, shared with this process, not stream-relative (which
    // would be near 0): the first lies before the probe ended and at most the device's buffering
    // (bounded here by 2 s) before it started.
    assert!(
        starts[0] <= after_ns && starts[0] + 2_000_000_000 >= before_ns,
        "first block at {} far from the probe's run [{before_ns}, {after_ns}]",
        starts[0]
    );
    for ((t0, len), t1) in starts.iter().zip(&lens).zip(starts.iter().skip(1)) {
        let end_ns = t0 + len * 1_000_000_000 / u64::from(RATE_HZ);
        assert!(*t1 > *t0, "timestamps not increasing: {t0} then {t1}");
        assert!(
            *t1 + 1 >= end_ns,
            "block at {t1} starts before the previous one ends at {end_ns}"
        );
    }
    println!(
        "cpal capture: {} blocks, {} overruns (the unpaced file plugin outruns the reader), {} stream errors",
        starts.len(),
        json["overruns"],
        json["stream_errors"]
    );
}

#[test]
fn record_writes_the_captured_samples_as_16_bit_wav() {
    let Some(home) = TapFileHome::prepare() else {
        return;
    };
    let out = home.path("clip.wav");
    let output = home.probe(&[
        "record",
        "--device",
        "tapfile",
        "--out",
        out.to_str().unwrap(),
        "--duration-s",
        "0.25",
    ]);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary = String::from_utf8_lossy(&output.stdout);
    assert!(summary.contains("peak"), "{summary}");
    let mut reader = hound::WavReader::open(&out).expect("reading the WAV");
    let spec = reader.spec();
    assert_eq!(
        (spec.channels, spec.sample_rate, spec.bits_per_sample),
        (1, RATE_HZ, 16)
    );
    let written: Vec<i16> = reader.samples::<i16>().map(Result::unwrap).collect();
    assert_eq!(written.len(), 11_025);
    assert_eq!(written[..], home.samples[..11_025]);
}

#[test]
fn devices_lists_the_file_plugin_input_and_how_it_opens() {
    let Some(home) = TapFileHome::prepare() else {
        return;
    };
    let output = home.probe(&["devices"]);
    let text = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{text}");
    assert!(text.contains("tapfile"), "{text}");
    assert!(text.contains("opens as 1 ch i16 at 44100 Hz"), "{text}");
    assert!(text.contains("Serial ports:"), "{text}");
}

#[test]
fn the_default_input_without_a_sound_card_is_reported_as_no_device() {
    let Some(home) = TapFileHome::prepare() else {
        return;
    };
    if Path::new("/dev/snd").exists() {
        shared::test_support::skip("this machine has /dev/snd, so its default input may open");
        return;
    }
    let output = home.probe(&["samples", "--count", "10"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(stderr.contains("no audio input device"), "{stderr}");
}
