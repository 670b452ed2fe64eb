//! `bico generate`: run a generation recipe into a BOP dataset folder, with a progress bar.

use std::process::ExitCode;

use anyhow::Context;
use bico_generator::job::{self, JobOptions};
use bico_generator::recipe::Recipe;

use crate::cli::GenerateArgs;

/// `bico generate --recipe FILE --out DIR ...`.
pub fn generate(a: &GenerateArgs) -> anyhow::Result<ExitCode> {
    let mut recipe = Recipe::load(&a.recipe)?;
    if let Some(n) = a.frames {
        recipe.frames = n;
    }
    if let Some(s) = a.seed {
        recipe.seed = s;
    }
    let shard = a.shard;
    anyhow::ensure!(a.jobs > 0, "--jobs must be at least 1");
    let opts = JobOptions {
        shard,
        backend: a.backend.into(),
        jobs: a.jobs,
        ..JobOptions::new(&a.out)
    };
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} frames  {per_sec}  eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let progress = |p: job::Progress| {
        bar.set_length(p.total);
        bar.set_position(p.done);
    };
    let summary = job::run(&recipe, &a.recipe, &opts, &progress)
        .with_context(|| format!("generating {} into {}", a.recipe.display(), a.out.display()))?;
    bar.finish_and_clear();
    println!("backend: {}", summary.backend);
    println!(
        "shard {shard}: scenes {}..{}, {} frames ({} written now, {} already done) in {:.1} s ({:.2} frames/s)",
        summary.scenes.start,
        summary.scenes.end,
        summary.frames_in_shard,
        summary.frames_written,
        summary.frames_skipped,
        summary.seconds,
        summary.frames_written as f64 / summary.seconds.max(1e-9)
    );
    let splits: Vec<&str> = summary.splits.iter().map(|s| s.split.as_str()).collect();
    println!("splits: {}", splits.join(", "));
    if summary.occlusion_frames > 0 {
        println!(
            "occlusion targets: {} frames, {} retried compositions, {} composer renders",
            summary.occlusion_frames, summary.occlusion_retries, summary.compose_renders
        );
    }
    if summary.depth_clamped > 0 {
        println!(
            "warning: {} depth pixels beyond 6.5535 m were clamped (depth_scale {})",
            summary.depth_clamped, recipe.images.depth_scale
        );
    }
    if a.preview {
        let path = a.out.join("preview.png");
        let n = job::preview::write_preview(&a.out, &summary.splits[0].split, 8, &path)?;
        println!("preview: {} ({n} frames)", path.display());
    }
    Ok(ExitCode::SUCCESS)
}
