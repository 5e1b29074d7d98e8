//! `report.md`: [`render`] turns the [`ReportInputs`] into markdown, with sections Training,
//! Configuration, Evaluation, Held-out references (when the run checked any), Figures (each a [`Figure`] with its [`FigureStatus`]), Audio and
//! Missing inputs. Paths are shown relative to the run directory.

use super::FigureSpec;
use super::evaluation::{EvalRows, Evaluation};
use super::held_out::HeldOutChecks;
use super::run_files::RunFiles;
use super::run_metrics::{EpisodeMetrics, UpdateMetrics, monotonic_span_s, session_wall_time_s};
use super::settings_summary::SettingsSummary;
use super::smoothing::WindowStats;

/// Whether a figure was drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FigureStatus {
    /// The PNG was written beside `report.md`.
    Written,
    /// The PNG was not drawn, for the reason given.
    Skipped(&'static str),
}

/// One figure of the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Figure {
    /// Its file and title.
    pub spec: FigureSpec,
    /// Whether it was drawn.
    pub status: FigureStatus,
}

/// Everything the report shows.
#[derive(Debug, Clone, Copy)]
pub struct ReportInputs<'a> {
    /// What the run directory holds.
    pub files: &'a RunFiles,
    /// From `episodes.csv`.
    pub episodes: &'a EpisodeMetrics,
    /// From `updates.csv`, when present.
    pub updates: Option<&'a UpdateMetrics>,
    /// Smoothing window (episodes).
    pub window: usize,
    /// Window stats per episode.
    pub stats: &'a [WindowStats],
    /// The settings files.
    pub settings: &'a SettingsSummary,
    /// The evaluation files.
    pub evaluation: &'a Evaluation,
    /// The held-out checks (none when the run made none).
    pub held_out: &'a HeldOutChecks,
    /// The figures, in order.
    pub figures: &'a [Figure],
    /// What was missing or skipped.
    pub notes: &'a [String],
}

/// The whole `report.md`.
pub fn render(inputs: &ReportInputs<'_>) -> String {
    let files = inputs.files;
    let run_dir = std::fs::canonicalize(&files.run_dir).unwrap_or_else(|_| files.run_dir.clone());
    let name = run_dir.file_name().map_or_else(
        || run_dir.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let mut out = format!(
        "# Run report: {name}\n\nRun directory: `{}`. Paths below are relative to it.\n",
        run_dir.display()
    );
    training(&mut out, inputs);
    configuration(&mut out, inputs.settings, files);
    evaluation(&mut out, inputs.evaluation);
    held_out(&mut out, inputs.held_out);
    figures(&mut out, inputs);
    audio(&mut out, files);
    out.push_str("\n## Missing inputs\n\n");
    if inputs.notes.is_empty() {
        out.push_str("Nothing: every input the report reads was found.\n");
    }
    for note in inputs.notes {
        out.push_str(&format!("- {note}\n"));
    }
    out
}

fn training(out: &mut String, inputs: &ReportInputs<'_>) {
    let episodes = inputs.episodes;
    let n = episodes.returns.len();
    let mut rows = vec![("episodes".to_owned(), n.to_string())];
    if let Some(flagged) = episodes.flagged {
        rows.push((
            "episodes flagged by the controller".to_owned(),
            flagged.to_string(),
        ));
    }
    if let Some(updates) = inputs.updates {
        rows.push(("PPO updates".to_owned(), updates.count.to_string()));
        if let Some(v) = updates.policy_versions.as_ref().and_then(|v| v.last()) {
            rows.push(("final policy version".to_owned(), v.to_string()));
        }
        if let Some(step) = updates.last_global_step {
            rows.push(("transitions trained on".to_owned(), step.to_string()));
        }
        if let Some(wall_s) = &updates.wall_s {
            rows.push((
                "learner wall time (`updates.csv` `time/wall_s`, summed over sessions)".to_owned(),
                duration(session_wall_time_s(wall_s)),
            ));
        }
    }
    if let Some(start_ns) = &episodes.start_ns {
        rows.push((
            "first to last episode start (`episodes.csv` `t_start_ns`)".to_owned(),
            duration(monotonic_span_s(start_ns)),
        ));
    }
    let policy = episodes.policy_returns();
    let returns: Vec<f64> = policy.iter().map(|&(_, r)| r).collect();
    let p = returns.len();
    rows.push((
        "episodes the policy played (the rest are the warm start's probes and demonstrations)"
            .to_owned(),
        p.to_string(),
    ));
    let w = inputs.window.min(p);
    let mean = |r: &[f64]| r.iter().sum::<f64>() / r.len().max(1) as f64;
    rows.push((
        format!("mean return of the policy's first {w} episodes"),
        number(mean(returns.get(..w).unwrap_or_default())),
    ));
    rows.push((
        format!("mean return of the policy's last {w} episodes"),
        number(mean(returns.get(p - w..).unwrap_or_default())),
    ));
    if let Some((i, best)) = inputs
        .stats
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.mean.total_cmp(&b.1.mean))
    {
        let episode = policy.get(i).map_or(i + 1, |&(x, _)| x as usize);
        rows.push((
            format!("best moving average ({} policy episodes)", inputs.window),
            format!("{} at episode {episode}", number(best.mean)),
        ));
    }
    if let Some(success) = episodes.policy_success() {
        let share = |s: &[bool]| s.iter().filter(|&&m| m).count() as f64 / s.len().max(1) as f64;
        rows.push((
            "policy episodes that matched the reference".to_owned(),
            format!("{:.0} %", 100.0 * share(&success)),
        ));
        rows.push((
            format!("of the policy's last {w} episodes"),
            format!(
                "{:.0} %",
                100.0 * share(success.get(p - w..).unwrap_or_default())
            ),
        ));
        if let Some(first) = episodes.success.as_ref().and_then(|s| {
            s.iter()
                .zip(&episodes.scripted)
                .position(|(&m, &sc)| m && !sc)
        }) {
            rows.push((
                "episodes played up to the policy's first match (every episode counts)".to_owned(),
                (first + 1).to_string(),
            ));
        }
    }
    let files = inputs.files;
    rows.push((
        "policy file".to_owned(),
        files
            .policy_file
            .as_ref()
            .map_or_else(|| "missing".to_owned(), |p| code(&files.display(p))),
    ));
    rows.push((
        "checkpoints".to_owned(),
        files.checkpoints.last().map_or_else(
            || "none".to_owned(),
            |p| {
                format!(
                    "{}, newest {}",
                    files.checkpoints.len(),
                    code(&files.display(p))
                )
            },
        ),
    ));
    out.push_str("\n## Training\n\n");
    table(
        out,
        &["quantity", "value"],
        rows.into_iter().map(|(k, v)| vec![k, v]),
    );
}

fn configuration(out: &mut String, settings: &SettingsSummary, files: &RunFiles) {
    out.push_str("\n## Configuration\n\n");
    let rows = settings.key_settings().into_iter().map(|s| {
        vec![
            s.label.to_owned(),
            code(s.key),
            s.value.unwrap_or_else(|| "not recorded".to_owned()),
        ]
    });
    table(out, &["setting", "key", "value"], rows);
    if settings.files.is_empty() {
        out.push_str("\nThe run directory has no settings file (`*.toml`).\n");
    }
    for file in &settings.files {
        out.push_str(&format!(
            "\n### {}\n\n```toml\n{}\n```\n",
            code(&files.display(&file.path)),
            file.text.trim_end()
        ));
    }
}

fn evaluation(out: &mut String, evaluation: &Evaluation) {
    out.push_str("\n## Evaluation\n\n");
    match &evaluation.summary {
        Some(summary) => {
            out.push_str("From `eval.json`:\n\n");
            let rows = summary
                .entries
                .iter()
                .map(|(k, v)| vec![k.clone(), v.clone()]);
            table(out, &["metric", "value"], rows);
            if !summary.missing.is_empty() {
                let missing: Vec<String> = summary.missing.iter().map(|k| code(k)).collect();
                out.push_str(&format!("\nNot in `eval.json`: {}.\n", missing.join(", ")));
            }
        }
        None => out.push_str(
            "The run directory has no `eval.json` (the output of `rt-controller tap --json`).\n",
        ),
    }
    match &evaluation.rows {
        Some(EvalRows {
            source,
            columns,
            rows,
        }) => {
            out.push_str(&format!(
                "\n### Per-episode rows ({}, {} rows)\n\n",
                code(source),
                rows.len()
            ));
            let header: Vec<&str> = columns.iter().map(String::as_str).collect();
            table(out, &header, rows.iter().cloned());
        }
        None => out.push_str(
            "\nNo per-episode evaluation rows (`eval.jsonl`, `eval.csv` or an array in \
             `eval.json`).\n",
        ),
    }
}

fn held_out(out: &mut String, checks: &HeldOutChecks) {
    if checks.checks.is_empty() {
        return;
    }
    out.push_str(
        "\n## Held-out references\n\nFrom `held-out.csv`: the policy's success on references \
         the run never trained on, at each check (mean action, fresh noise, a simulated copy of \
         the rig), against the episodes trained.\n\n",
    );
    let beats = checks.beat_counts();
    let mut header = vec![
        "episodes played".to_owned(),
        "policy version".to_owned(),
        "held-out episodes".to_owned(),
        "success".to_owned(),
    ];
    header.extend(beats.iter().map(|b| format!("{b} beat(s)")));
    let rows = checks.checks.iter().map(|check| {
        let mut row = vec![
            check.episodes_played.to_string(),
            check.policy_version.to_string(),
            check.episodes.to_string(),
            format!("{:.2}", check.success_rate),
        ];
        row.extend(beats.iter().map(|b| {
            check
                .by_beats
                .get(b)
                .map_or_else(|| "-".to_owned(), |(_, share)| format!("{share:.2}"))
        }));
        row
    });
    let header: Vec<&str> = header.iter().map(String::as_str).collect();
    table(out, &header, rows);
}

fn figures(out: &mut String, inputs: &ReportInputs<'_>) {
    out.push_str("\n## Figures\n");
    for figure in inputs.figures {
        let FigureSpec { file_name, title } = figure.spec;
        out.push_str(&format!("\n### {title}\n\n"));
        match figure.status {
            FigureStatus::Written => out.push_str(&format!("![{title}]({file_name})\n")),
            FigureStatus::Skipped(reason) => out.push_str(&format!(
                "`{file_name}` was not drawn. This figure was skipped: {reason}.\n"
            )),
        }
    }
    out.push_str(&format!(
        "\nThe learning curve's line is a centred moving average over {} episodes and its band \
         ± one standard deviation over the same window; dashed vertical lines mark PPO updates. \
         In the overlays, thin vertical lines are librosa onsets and wide translucent bands the \
         beats, in each clip's colour.\n",
        inputs.window
    ));
}

fn audio(out: &mut String, files: &RunFiles) {
    out.push_str("\n## Audio\n\n");
    let reference = files
        .reference_wav
        .as_ref()
        .map_or_else(|| "missing".to_owned(), |p| code(&files.display(p)));
    let rows = std::iter::once(vec!["reference".to_owned(), reference]).chain(
        files
            .selected_wavs()
            .into_iter()
            .map(|(role, p)| vec![role, code(&files.display(p))]),
    );
    table(out, &["clip", "file"], rows);
    if let Some(wavs) = &files.episode_wavs {
        out.push_str(&format!(
            "\n{} WAVs in `{}/`, sorted by file name.\n",
            wavs.paths.len(),
            wavs.dir_name
        ));
    } else {
        out.push_str("\nNo generated clip in `eval/` or `wav/`.\n");
    }
}

/// A markdown table; cells are escaped.
fn table(out: &mut String, header: &[&str], rows: impl Iterator<Item = Vec<String>>) {
    let line = |cells: &mut dyn Iterator<Item = String>| {
        let cells: Vec<String> = cells.map(|c| escape(&c)).collect();
        format!("| {} |\n", cells.join(" | "))
    };
    out.push_str(&line(&mut header.iter().map(|h| (*h).to_owned())));
    out.push_str(&line(&mut header.iter().map(|_| "---".to_owned())));
    for row in rows {
        out.push_str(&line(&mut row.into_iter()));
    }
}

fn escape(cell: &str) -> String {
    cell.replace('|', "\\|").replace('\n', " ")
}

fn code(text: &str) -> String {
    format!("`{text}`")
}

/// A number with at most four decimals, trailing zeros dropped; tiny values in scientific form.
pub fn number(v: f64) -> String {
    if !v.is_finite() {
        return v.to_string();
    }
    if v != 0.0 && v.abs() < 1e-3 {
        return format!("{v:.3e}");
    }
    let fixed = format!("{v:.4}");
    let trimmed = fixed.trim_end_matches('0').trim_end_matches('.');
    if trimmed == "-0" {
        "0".to_owned()
    } else {
        trimmed.to_owned()
    }
}

/// Seconds, with minutes or hours in brackets once they help.
fn duration(s: f64) -> String {
    match s {
        s if s < 60.0 => format!("{s:.1} s"),
        s if s < 3600.0 => format!("{s:.1} s ({:.1} min)", s / 60.0),
        s => format!("{s:.0} s ({:.2} h)", s / 3600.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_drop_trailing_zeros_and_keep_small_values_readable() {
        assert_eq!(number(-36.0), "-36");
        assert_eq!(number(3.25), "3.25");
        assert_eq!(number(2.0 / 3.0), "0.6667");
        assert_eq!(number(0.00002), "2.000e-5");
        assert_eq!(number(-0.00001), "-1.000e-5");
        assert_eq!(number(0.0), "0");
        assert_eq!(number(f64::NAN), "NaN");
    }

    #[test]
    fn durations_add_minutes_and_hours() {
        assert_eq!(duration(42.31), "42.3 s");
        assert_eq!(duration(90.0), "90.0 s (1.5 min)");
        assert_eq!(duration(5400.0), "5400 s (1.50 h)");
    }

    #[test]
    fn table_cells_are_escaped() {
        let mut sut = String::new();
        table(
            &mut sut,
            &["a", "b"],
            std::iter::once(vec!["x|y".to_owned(), "1\n2".to_owned()]),
        );
        assert_eq!(sut, "| a | b |\n| --- | --- |\n| x\\|y | 1 2 |\n");
    }
}
