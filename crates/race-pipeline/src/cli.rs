//! Minimal `--flag value` parsing for the examples (no extra dependency).

use anyhow::{Context, Result, bail};

/// The flags of the examples that take no value; every other flag needs one.
pub const SWITCHES: [&str; 5] = ["quick", "no-byol", "no-gif", "no-perception", "force"];

/// Command-line flags of an example: `--name value` pairs and bare `--switch`es
/// (the names in [`SWITCHES`]).
#[derive(Clone, Debug, Default)]
pub struct Flags {
    pairs: Vec<(String, Option<String>)>,
}

impl Flags {
    /// Parses `std::env::args()`, skipping the program name. `known` lists
    /// every accepted flag (without `--`); anything else is an error that
    /// names it.
    pub fn parse(known: &[&str]) -> Result<Self> {
        Self::parse_from(std::env::args().skip(1), known)
    }

    /// Parses the given arguments; see [`Flags::parse`].
    pub fn parse_from(args: impl IntoIterator<Item = String>, known: &[&str]) -> Result<Self> {
        let args: Vec<String> = args.into_iter().collect();
        let mut pairs = Vec::new();
        let mut i = 0;
        while i < args.len() {
            let Some(name) = args[i].strip_prefix("--") else {
                bail!(
                    "unexpected argument `{}` (flags look like --name value)",
                    args[i]
                );
            };
            if !known.contains(&name) {
                bail!(
                    "unknown flag `--{name}`; accepted: {}",
                    known
                        .iter()
                        .map(|k| format!("--{k}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
            let value = args.get(i + 1).filter(|v| !v.starts_with("--")).cloned();
            if value.is_none() && !SWITCHES.contains(&name) {
                bail!(
                    "flag `--{name}` needs a value (e.g. `--{name} VALUE`); {}",
                    match args.get(i + 1) {
                        Some(next) => format!("it was followed by `{next}`"),
                        None => "it was the last argument".to_string(),
                    }
                );
            }
            if value.is_some() && SWITCHES.contains(&name) {
                bail!(
                    "`--{name}` is a switch and takes no value (got `{}`)",
                    args[i + 1]
                );
            }
            i += if value.is_some() { 2 } else { 1 };
            pairs.push((name.to_string(), value));
        }
        Ok(Self { pairs })
    }

    /// The value of `--name`, if given.
    pub fn get(&self, name: &str) -> Option<&str> {
        self.pairs
            .iter()
            .rev()
            .find(|(n, _)| n == name)
            .and_then(|(_, v)| v.as_deref())
    }

    /// Whether the bare switch `--name` was given.
    pub fn has(&self, name: &str) -> bool {
        self.pairs.iter().any(|(n, _)| n == name)
    }

    /// The value of `--name` parsed as `T`, or `default`.
    pub fn parse_or<T: std::str::FromStr>(&self, name: &str, default: T) -> Result<T>
    where
        T::Err: std::fmt::Display,
    {
        match self.get(name) {
            None => Ok(default),
            Some(v) => v
                .parse::<T>()
                .map_err(|e| anyhow::anyhow!("{e}"))
                .with_context(|| format!("bad value `{v}` for --{name}")),
        }
    }

    /// [`Flags::parse_or`] for a count that must be at least `min` (a zero
    /// divisor, an empty run): a smaller value is an error naming the flag.
    pub fn parse_at_least<T>(&self, name: &str, default: T, min: T) -> Result<T>
    where
        T: std::str::FromStr + PartialOrd + std::fmt::Display + Copy,
        T::Err: std::fmt::Display,
    {
        let v = self.parse_or(name, default)?;
        if v < min {
            bail!("--{name} must be at least {min}, got {v}");
        }
        Ok(v)
    }
}

/// Checks a training run's checkpoint path before any work starts: it must
/// end in `.safetensors` (the config and manifest beside it are named after
/// it, so another name would make the manifest overwrite the weights), its
/// directory must be writable, and it must not replace an existing
/// checkpoint unless `force` (`--force`).
pub fn check_checkpoint_out(path: &str, force: bool) -> Result<()> {
    if !path.ends_with(".safetensors") {
        bail!(
            "--out `{path}` must end in `.safetensors` (its config and manifest are written beside it as `<stem>.json` and `<stem>-manifest.json`)"
        );
    }
    let p = std::path::Path::new(path);
    if p.exists() && !force {
        bail!(
            "--out `{path}` exists: pass another --out, or --force to overwrite it (it may be a shipped model)"
        );
    }
    let dir = match p.parent() {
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
    use super::*;

    #[test]
    fn parses_pairs_switches_and_rejects_unknown() {
        let f = Flags::parse_from(
            ["--track", "splits", "--quick", "--seed", "3"].map(String::from),
            &["track", "quick", "seed"],
        )
        .unwrap();
        assert_eq!(f.get("track"), Some("splits"));
        assert!(f.has("quick"));
        assert_eq!(f.parse_or("seed", 0u64).unwrap(), 3);
        assert_eq!(f.parse_or("steps", 7u64).unwrap(), 7);
        let e = Flags::parse_from(["--bogus".to_string()], &["track"]).unwrap_err();
        assert!(e.to_string().contains("--bogus"));
    }

    #[test]
    fn checkpoint_outputs_are_checked_before_work() {
        let dir = std::env::temp_dir().join(format!("vr-out-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bare = dir.join("teacher").to_string_lossy().into_owned();
        let e = check_checkpoint_out(&bare, false).unwrap_err();
        assert!(e.to_string().contains(".safetensors"), "{e}");
        let existing = dir.join("t.safetensors");
        std::fs::write(&existing, b"x").unwrap();
        let existing = existing.to_string_lossy().into_owned();
        let e = check_checkpoint_out(&existing, false).unwrap_err();
        assert!(e.to_string().contains("--force"), "{e}");
        check_checkpoint_out(&existing, true).unwrap();
        let fresh = dir
            .join("sub/new.safetensors")
            .to_string_lossy()
            .into_owned();
        check_checkpoint_out(&fresh, false).unwrap();
        // A directory that cannot be created names itself.
        let blocked = format!("{existing}/x/y.safetensors");
        let e = check_checkpoint_out(&blocked, false).unwrap_err();
        assert!(format!("{e:#}").contains(&existing), "{e:#}");
    }

    #[test]
    fn counts_below_their_minimum_are_errors_naming_the_flag() {
        let f = Flags::parse_from(
            ["--eval-every", "0"].map(String::from),
            &["eval-every", "steps"],
        )
        .unwrap();
        let e = f.parse_at_least("eval-every", 10usize, 1).unwrap_err();
        assert!(
            e.to_string()
                .contains("--eval-every must be at least 1, got 0"),
            "{e}"
        );
        assert_eq!(f.parse_at_least("steps", 5u64, 1).unwrap(), 5);
    }

    #[test]
    fn a_flag_without_its_value_is_an_error_not_the_default() {
        // `race --weights --policy teacher` must not fly the default weights.
        let e = Flags::parse_from(
            ["--weights", "--policy", "teacher"].map(String::from),
            &["weights", "policy"],
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("--weights") && e.to_string().contains("needs a value"),
            "{e}"
        );
        let e = Flags::parse_from(["--seed".to_string()], &["seed"]).unwrap_err();
        assert!(e.to_string().contains("last argument"), "{e}");
        let e = Flags::parse_from(["--quick", "3"].map(String::from), &["quick"]).unwrap_err();
        assert!(e.to_string().contains("switch"), "{e}");
        // Negative numbers are values.
        let f = Flags::parse_from(["--hue", "-0.5"].map(String::from), &["hue"]).unwrap();
        assert_eq!(f.parse_or("hue", 0.0f32).unwrap(), -0.5);
    }

    proptest::proptest! {
        #[test]
        fn number_parsing_never_panics(value in ".{0,40}", name in "[a-z-]{1,12}") {
            let args = [format!("--{name}"), value.clone()];
            if let Ok(f) = Flags::parse_from(args, &[name.as_str()]) {
                let _ = f.parse_or::<f32>(&name, 0.0);
                let _ = f.parse_or::<f64>(&name, 0.0);
                let _ = f.parse_or::<u64>(&name, 0);
                let _ = f.parse_or::<usize>(&name, 0);
                let _ = f.parse_at_least::<usize>(&name, 1, 1);
                let _ = f.parse_or::<i64>(&name, 0);
            }
        }
    }
}
