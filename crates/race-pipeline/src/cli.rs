//! Command-line helpers shared by the examples (their flags are `clap`
//! derives; recipes come from [`crate::recipe`]).

use anyhow::{Context, Result, bail};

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
