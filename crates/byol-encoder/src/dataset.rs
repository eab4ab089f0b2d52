//! Image datasets on disk: shards of raw images with their ground truth,
//! and a manifest.
//!
//! A dataset directory holds `manifest.json` ([`DatasetManifest`]) and, per
//! shard `k`, `shard-k.bin` (the images, `n × S × S × 3` bytes, row-major
//! RGB) and `shard-k.json` ([`ShardLabels`]: per image the ground truth of
//! every gate, the body pose and the track).

use std::path::{Path, PathBuf};

use gate_render::GateTruth;
use serde::{Deserialize, Serialize};

use crate::error::{EncoderError, Result};

/// Labels of one shard.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ShardLabels {
    /// Image side in pixels.
    pub image_size: usize,
    /// Track of each image.
    pub tracks: Vec<String>,
    /// Body pose of each image: position (m) then quaternion `x, y, z, w`.
    pub poses: Vec<[f32; 7]>,
    /// Ground truth of every gate, per image.
    pub truth: Vec<Vec<GateTruth>>,
}

/// What a dataset directory holds and how it was made.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DatasetManifest {
    /// Images in all shards.
    pub count: usize,
    /// Image side in pixels.
    pub image_size: usize,
    /// Seed of the generator.
    pub seed: u64,
    /// Tracks rendered.
    pub tracks: Vec<String>,
    /// Shard base names, in order (`shard-000`, …).
    pub shards: Vec<String>,
    /// Images per shard, in order.
    pub shard_counts: Vec<usize>,
    /// How the viewpoints were produced.
    pub source: String,
    /// The command that wrote it.
    pub command: String,
    /// Git revision of the code that wrote it.
    pub git_revision: String,
    /// Fraction of images rendered with visual distractors in the scene
    /// (0 for a clean dataset; absent in manifests written before it
    /// existed, which were all clean).
    #[serde(default)]
    pub distractor_prob: f32,
    /// Most blue boxes in a distractor scene (each such scene draws 0..=this).
    #[serde(default)]
    pub max_blue_boxes: usize,
    /// Most random objects in a distractor scene (each draws 0..=this).
    #[serde(default)]
    pub max_random_objects: usize,
    /// Fraction of images rendered with the warehouse's surfaces in random
    /// colours (`gate_render::RoomColors::random`; 0, and absent in
    /// manifests written before it existed: the warehouse's own colours).
    #[serde(default)]
    pub room_color_prob: f32,
}

/// A dataset in memory.
#[derive(Clone, Debug, Default)]
pub struct Dataset {
    /// Image side.
    pub image_size: usize,
    /// All images, `n × S × S × 3` bytes.
    pub images: Vec<u8>,
    /// Labels, concatenated over shards.
    pub labels: ShardLabels,
    /// Shard index of each image.
    pub shard_of: Vec<usize>,
}

impl Dataset {
    /// Number of images.
    pub fn len(&self) -> usize {
        self.labels.truth.len()
    }

    /// No images.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Bytes of one image.
    pub fn image_len(&self) -> usize {
        self.image_size * self.image_size * 3
    }

    /// Image `i`.
    pub fn image(&self, i: usize) -> &[u8] {
        let l = self.image_len();
        &self.images[i * l..(i + 1) * l]
    }

    /// Reads a dataset directory written by [`ShardWriter`], checking sizes.
    pub fn load(dir: impl AsRef<Path>) -> Result<(Self, DatasetManifest)> {
        let dir = dir.as_ref();
        let mpath = dir.join("manifest.json");
        let text = std::fs::read_to_string(&mpath).map_err(|e| EncoderError::Dataset {
            path: mpath.display().to_string(),
            reason: format!("cannot read the manifest ({e}); build the dataset first"),
        })?;
        let manifest: DatasetManifest =
            serde_json::from_str(&text).map_err(|e| EncoderError::Dataset {
                path: mpath.display().to_string(),
                reason: e.to_string(),
            })?;
        let s = manifest.image_size;
        let mut ds = Dataset {
            image_size: s,
            images: Vec::with_capacity(manifest.count * s * s * 3),
            ..Default::default()
        };
        ds.labels.image_size = s;
        for (k, name) in manifest.shards.iter().enumerate() {
            let bin = dir.join(format!("{name}.bin"));
            let lab = dir.join(format!("{name}.json"));
            let bytes = std::fs::read(&bin).map_err(|e| EncoderError::io(&bin, e))?;
            let text = std::fs::read_to_string(&lab).map_err(|e| EncoderError::io(&lab, e))?;
            let labels: ShardLabels =
                serde_json::from_str(&text).map_err(|e| EncoderError::Dataset {
                    path: lab.display().to_string(),
                    reason: e.to_string(),
                })?;
            let n = labels.truth.len();
            if labels.image_size != s
                || bytes.len() != n * s * s * 3
                || labels.poses.len() != n
                || labels.tracks.len() != n
            {
                return Err(EncoderError::Dataset {
                    path: bin.display().to_string(),
                    reason: format!(
                        "{} bytes and {n} labels ({} poses, {} tracks) at {}px; expected {} bytes at {s}px",
                        bytes.len(),
                        labels.poses.len(),
                        labels.tracks.len(),
                        labels.image_size,
                        n * s * s * 3
                    ),
                });
            }
            ds.images.extend_from_slice(&bytes);
            ds.labels.tracks.extend(labels.tracks);
            ds.labels.poses.extend(labels.poses);
            ds.labels.truth.extend(labels.truth);
            ds.shard_of.extend(std::iter::repeat_n(k, n));
        }
        if ds.len() != manifest.count {
            return Err(EncoderError::Dataset {
                path: mpath.display().to_string(),
                reason: format!(
                    "manifest says {} images, shards hold {}",
                    manifest.count,
                    ds.len()
                ),
            });
        }
        Ok((ds, manifest))
    }
}

/// Writes a dataset shard by shard.
#[derive(Debug)]
pub struct ShardWriter {
    dir: PathBuf,
    manifest: DatasetManifest,
}

impl ShardWriter {
    /// Starts a dataset in `dir` (created if needed); `manifest` holds the
    /// description, its counts and shard list are filled in as shards come.
    pub fn new(dir: impl AsRef<Path>, mut manifest: DatasetManifest) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        std::fs::create_dir_all(&dir).map_err(|e| EncoderError::io(&dir, e))?;
        manifest.count = 0;
        manifest.shards.clear();
        manifest.shard_counts.clear();
        Ok(Self { dir, manifest })
    }

    /// Writes one shard: `images` (`n × S × S × 3`) and its labels.
    pub fn write(&mut self, images: &[u8], labels: &ShardLabels) -> Result<()> {
        let s = self.manifest.image_size;
        let n = labels.truth.len();
        if images.len() != n * s * s * 3 || labels.poses.len() != n || labels.tracks.len() != n {
            return Err(EncoderError::Shape {
                what: "shard".into(),
                expected: format!("{} bytes, {n} poses and tracks", n * s * s * 3),
                got: format!(
                    "{} bytes, {} poses, {} tracks",
                    images.len(),
                    labels.poses.len(),
                    labels.tracks.len()
                ),
            });
        }
        let name = format!("shard-{:03}", self.manifest.shards.len());
        let bin = self.dir.join(format!("{name}.bin"));
        std::fs::write(&bin, images).map_err(|e| EncoderError::io(&bin, e))?;
        let lab = self.dir.join(format!("{name}.json"));
        let text = serde_json::to_string(labels).map_err(|e| EncoderError::io(&lab, e))?;
        std::fs::write(&lab, text).map_err(|e| EncoderError::io(&lab, e))?;
        self.manifest.shards.push(name);
        self.manifest.shard_counts.push(n);
        self.manifest.count += n;
        Ok(())
    }

    /// The manifest so far (to fill in descriptions before
    /// [`ShardWriter::finish`]).
    pub fn manifest_mut(&mut self) -> &mut DatasetManifest {
        &mut self.manifest
    }

    /// Writes `manifest.json` and returns the manifest.
    pub fn finish(self) -> Result<DatasetManifest> {
        let p = self.dir.join("manifest.json");
        let text =
            serde_json::to_string_pretty(&self.manifest).map_err(|e| EncoderError::io(&p, e))?;
        std::fs::write(&p, text).map_err(|e| EncoderError::io(&p, e))?;
        Ok(self.manifest)
    }
}
