//! Manifests written beside trained weights: the command, seed, git
//! revision and measured metrics that produced them.

use serde::Serialize;

/// The git revision the running binary was built from (`git rev-parse
/// HEAD` at build time, with `-dirty` when the work tree then had
/// uncommitted changes to tracked files; `unknown` outside a repository).
/// Embedded by the build script, so a run started from an old binary
/// records the code it actually runs.
pub fn git_revision() -> String {
    env!("VISION_RACING_GIT_REVISION").to_string()
}

/// The command line that started this process.
pub fn command_line() -> String {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let exe = std::env::args().next().unwrap_or_default();
    let name = std::path::Path::new(&exe)
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or(exe);
    format!("cargo run --release --example {name} -- {}", args.join(" "))
        .trim_end_matches(" -- ")
        .to_string()
}

/// The rendering device a run used, e.g. `llvmpipe (LLVM 15.0.6, 256
/// bits) on Vulkan`. Software rasterisers differ in edge rounding
/// (lavapipe on Vulkan, llvmpipe on GL), so a marginal flight can end
/// differently on the two; results record which one produced them.
pub fn renderer_label(renderer: &gate_render::Renderer) -> String {
    let info = renderer.adapter_info();
    format!("{} on {:?}", info.name, info.backend)
}

/// Writes `value` as pretty JSON to `path` (creating directories) as one
/// unit: a reader never sees a half-written file; errors name the path.
pub fn write_json(path: impl AsRef<std::path::Path>, value: &impl Serialize) -> anyhow::Result<()> {
    use anyhow::Context;
    let path = path.as_ref();
    let text = serde_json::to_string_pretty(value)?;
    byol_encoder::checkpoint::write_atomic(path, text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}
