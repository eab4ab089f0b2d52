//! Embeds the git revision the pipeline is built from, so the manifests
//! they write beside trained weights name the code that produced them
//! (not whatever the work tree holds when the run starts).

fn main() {
    // Directories are scanned recursively for changes; `.git/index`
    // changes on `git add` / `git commit`, `.git/HEAD` on checkout.
    for p in [
        "../../.git/HEAD",
        "../../.git/index",
        "build.rs",
        "Cargo.toml",
        "src",
        "../../Cargo.toml",
        "../../Cargo.lock",
        "../../examples",
        "../../tests",
        "../../crates",
    ] {
        println!("cargo:rerun-if-changed={p}");
    }
    let run = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            // `git status` would otherwise refresh `.git/index`, which
            // would rerun this script on every build.
            .env("GIT_OPTIONAL_LOCKS", "0")
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    let rev = match run(&["rev-parse", "HEAD"]) {
        Some(rev) => {
            let dirty = run(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            if dirty { format!("{rev}-dirty") } else { rev }
        }
        None => "unknown".into(),
    };
    println!("cargo:rustc-env=VISION_RACING_GIT_REVISION={rev}");
}
