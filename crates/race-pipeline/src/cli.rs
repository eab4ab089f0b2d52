//! Command-line helpers shared by the examples (their flags are `clap`
//! derives; recipes come from [`crate::recipe`]).

use anyhow::{Context, Result, bail};

/// Fixes the thread counts candle reads from the environment, when they
/// are unset and the process has a single thread (call it first in `main`):
/// `RAYON_NUM_THREADS` to the available parallelism (rayon's own default,
/// so its pool does not change) and `CANDLE_NUM_THREADS` to 1, what
/// `cargo run` sets from `.cargo/config.toml`, so a binary started
/// directly runs as under `cargo run`.
///
/// Without `RAYON_NUM_THREADS`, candle 0.11 derives the GEMM thread count
/// from `/proc/cpuinfo` on every matrix product: in the teacher's PPO
/// rollout (six small products per step) that read cost a third of the
/// rollout's time (measured 216 k against 341 k env steps/s). The counts
/// do not change results: seeded runs are the same for any thread count.
///
/// Elsewhere than on Linux, or with other threads already running
/// (setting the environment would then race with their reads), it does
/// nothing.
pub fn init_threads() {
    #[cfg(target_os = "linux")]
    {
        let single_threaded =
            std::fs::read_dir("/proc/self/task").is_ok_and(|tasks| tasks.count() == 1);
        if !single_threaded {
            return;
        }
        let n = std::thread::available_parallelism().map_or(1, |n| n.get());
        for (key, value) in [
            ("RAYON_NUM_THREADS", n.to_string()),
            ("CANDLE_NUM_THREADS", "1".to_string()),
        ] {
            if std::env::var_os(key).is_none() {
                // SAFETY: the process has one thread (checked above), so no
                // other thread reads or writes the environment meanwhile.
                #[allow(unsafe_code)]
                unsafe {
                    std::env::set_var(key, value)
                };
            }
        }
    }
}

/// Checks a training run's checkpoint path before any work starts: it must
/// end in `.safetensors` (the config and manifest beside it are named after
/// it, so another name would make the manifest overwrite the weights), its
/// directory must be writable, and it must not replace an existing
/// checkpoint unless `force` (`--force`).
pub fn check_checkpoint_out(path: &std::path::Path, force: bool) -> Result<()> {
    let shown = path.display();
    if path.extension().is_none_or(|e| e != "safetensors") {
        bail!(
            "--out `{shown}` must end in `.safetensors` (the weights, configuration and model card are one file)"
        );
    }
    if path.exists() && !force {
        bail!(
            "--out `{shown}` exists: pass another --out, or --force to overwrite it (it may be a shipped model)"
        );
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir)
        .with_context(|| format!("creating the output directory `{}`", dir.display()))?;
    let probe = dir.join(format!(".write-probe-{}", std::process::id()));
    std::fs::write(&probe, b"")
        .with_context(|| format!("output directory `{}` is not writable", dir.display()))?;
    std::fs::remove_file(&probe)
        .with_context(|| format!("removing the probe file `{}`", probe.display()))?;
    Ok(())
}

/// A Table II distractor cell from the examples' `--blue-boxes N` /
/// `--random-objects M` flags (random objects, when given, replace the
/// blue boxes): `(blue boxes, random objects, label)`, the label as the
/// tables name the cell (`60 blue boxes`).
pub fn distractor_cell(blue_boxes: usize, random_objects: Option<usize>) -> (usize, usize, String) {
    match random_objects {
        Some(n) => (0, n, format!("{n} random objects")),
        None => (blue_boxes, 0, format!("{blue_boxes} blue boxes")),
    }
}

/// A progress bar over `len` items of `what` (elapsed time, count, ETA),
/// drawn on standard error and hidden when that is not a terminal.
pub fn progress_bar(len: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    if let Ok(style) = indicatif::ProgressStyle::with_template(&format!(
        "[{{elapsed_precise}}] {{bar:30}} {{pos}}/{{len}} {what} (ETA {{eta}})"
    )) {
        bar.set_style(style);
    }
    bar
}

#[cfg(test)]
mod tests {
    use super::check_checkpoint_out;

    #[test]
    fn checkpoint_outputs_are_checked_before_work() {
        let dir = std::env::temp_dir().join(format!("vr-out-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bare = dir.join("teacher").to_string_lossy().into_owned();
        let e = check_checkpoint_out(std::path::Path::new(&bare), false).unwrap_err();
        assert!(e.to_string().contains(".safetensors"), "{e}");
        let existing = dir.join("t.safetensors");
        std::fs::write(&existing, b"x").unwrap();
        let existing = existing.to_string_lossy().into_owned();
        let e = check_checkpoint_out(std::path::Path::new(&existing), false).unwrap_err();
        assert!(e.to_string().contains("--force"), "{e}");
        check_checkpoint_out(std::path::Path::new(&existing), true).unwrap();
        let fresh = dir
            .join("sub/new.safetensors")
            .to_string_lossy()
            .into_owned();
        check_checkpoint_out(std::path::Path::new(&fresh), false).unwrap();
        // A directory that cannot be created names itself.
        let blocked = format!("{existing}/x/y.safetensors");
        let e = check_checkpoint_out(std::path::Path::new(&blocked), false).unwrap_err();
        assert!(format!("{e:#}").contains(&existing), "{e:#}");
    }
}
