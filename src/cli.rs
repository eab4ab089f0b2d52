//! Minimal `--flag value` parsing for the examples (no extra dependency).

use anyhow::{Context, Result, bail};

/// Command-line flags of an example: `--name value` pairs and bare `--switch`es.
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
}
