//! Dataset shards: a written dataset reads back unchanged, manifests from
//! before the distractor fields read as clean, and a damaged shard is a
//! typed error naming the file.

use byol_encoder::{Dataset, DatasetManifest, EncoderError, ShardLabels, ShardWriter};
use gate_render::{CameraConfig, Pose, Scene};
use glam::{Quat, Vec3};

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("byol-dataset-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Two shards of `n` images each with real ground truth from the demo scene.
fn write_dataset(
    dir: &std::path::Path,
    size: usize,
    n: usize,
    prob: f32,
) -> byol_encoder::Result<Vec<u8>> {
    let scene = Scene::demo_circle();
    let camera = CameraConfig::default();
    let mut writer = ShardWriter::new(
        dir,
        DatasetManifest {
            image_size: size,
            seed: 3,
            tracks: vec!["demo".into()],
            distractor_prob: prob,
            max_blue_boxes: 60,
            max_random_objects: 10,
            ..Default::default()
        },
    )?;
    let mut all = Vec::new();
    for shard in 0..2 {
        let images: Vec<u8> = (0..n * size * size * 3)
            .map(|i| ((i * 7 + shard * 13) % 251) as u8)
            .collect();
        let mut labels = ShardLabels {
            image_size: size,
            ..Default::default()
        };
        for k in 0..n {
            let p = Pose::new(
                Vec3::new(-3.0 + k as f32 * 0.1, 0.5 * shard as f32, 1.5),
                Quat::from_rotation_z(0.1 * k as f32),
            );
            labels.tracks.push("demo".into());
            labels
                .poses
                .push([p.position.x, p.position.y, p.position.z, 0.0, 0.0, 0.0, 1.0]);
            labels.truth.push(scene.ground_truth(&camera, &p));
        }
        writer.write(&images, &labels)?;
        all.extend(images);
    }
    writer.finish()?;
    Ok(all)
}

#[test]
fn a_written_dataset_reads_back_unchanged_with_its_distractor_settings() {
    let dir = temp_dir("roundtrip");
    let images = write_dataset(&dir, 8, 5, 0.5).unwrap();
    let (ds, m) = Dataset::load(&dir).unwrap();
    assert_eq!(ds.len(), 10);
    assert_eq!(ds.images, images);
    assert_eq!(ds.shard_of, vec![0, 0, 0, 0, 0, 1, 1, 1, 1, 1]);
    assert_eq!(m.count, 10);
    assert_eq!(m.shard_counts, vec![5, 5]);
    assert_eq!(
        (m.distractor_prob, m.max_blue_boxes, m.max_random_objects),
        (0.5, 60, 10)
    );
    assert!(
        ds.labels
            .truth
            .iter()
            .all(|t| t.len() == Scene::demo_circle().gates.len())
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_manifest_without_distractor_fields_reads_as_a_clean_dataset() {
    let dir = temp_dir("old-manifest");
    write_dataset(&dir, 8, 3, 0.25).unwrap();
    let path = dir.join("manifest.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let obj = v.as_object_mut().unwrap();
    for k in ["distractor_prob", "max_blue_boxes", "max_random_objects"] {
        assert!(obj.remove(k).is_some(), "{k} is written");
    }
    std::fs::write(&path, serde_json::to_string(&v).unwrap()).unwrap();
    let (ds, m) = Dataset::load(&dir).unwrap();
    assert_eq!(ds.len(), 6);
    assert_eq!(
        (m.distractor_prob, m.max_blue_boxes, m.max_random_objects),
        (0.0, 0, 0)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_truncated_shard_is_an_error_naming_it() {
    let dir = temp_dir("truncated");
    write_dataset(&dir, 8, 3, 0.0).unwrap();
    let bin = dir.join("shard-001.bin");
    let bytes = std::fs::read(&bin).unwrap();
    std::fs::write(&bin, &bytes[..bytes.len() - 1]).unwrap();
    match Dataset::load(&dir) {
        Err(EncoderError::Dataset { path, reason }) => {
            assert!(path.ends_with("shard-001.bin"), "{path}");
            assert!(reason.contains("expected 576 bytes"), "{reason}");
        }
        other => panic!("expected a dataset error, got {other:?}"),
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
