//! Augmentations keep the image shape and the [0, 1] range and change
//! pixels as specified: cutout-color fills rectangles with one colour each
//! and leaves every other pixel alone; random convolution changes colours
//! everywhere but not the geometry (a 1×1 kernel maps equal input pixels
//! to equal output pixels); views are seeded per image, independent of
//! the thread count.

use byol_encoder::{AugmentConfig, augment_batch, cutout_color, random_convolution};
use rand::SeedableRng;
use rand::rngs::SmallRng;

const S: usize = 32;

/// A two-colour test image: left half dark red, right half light blue.
fn two_tone() -> Vec<f32> {
    let mut img = vec![0f32; S * S * 3];
    for y in 0..S {
        for x in 0..S {
            let c = if x < S / 2 {
                [0.6, 0.1, 0.1]
            } else {
                [0.3, 0.5, 0.9]
            };
            img[(y * S + x) * 3..][..3].copy_from_slice(&c);
        }
    }
    img
}

#[test]
fn cutout_fills_rectangles_and_nothing_else() {
    let cfg = AugmentConfig {
        max_cutouts: 1,
        min_cutout_px: 5,
        max_cutout_px: 8,
        ..Default::default()
    };
    for seed in 0..20 {
        let orig = two_tone();
        let mut img = orig.clone();
        cutout_color(&mut img, S, S, &cfg, &mut SmallRng::seed_from_u64(seed));
        assert_eq!(img.len(), orig.len());
        let changed: Vec<(usize, usize)> = (0..S * S)
            .filter(|&p| img[p * 3..p * 3 + 3] != orig[p * 3..p * 3 + 3])
            .map(|p| (p % S, p / S))
            .collect();
        assert!(!changed.is_empty(), "seed {seed}: nothing changed");
        let (x0, x1) = (
            changed.iter().map(|c| c.0).min().expect("x"),
            changed.iter().map(|c| c.0).max().expect("x"),
        );
        let (y0, y1) = (
            changed.iter().map(|c| c.1).min().expect("y"),
            changed.iter().map(|c| c.1).max().expect("y"),
        );
        assert!(
            x1 - x0 < 8 && y1 - y0 < 8,
            "seed {seed}: change spans more than one rectangle"
        );
        // Inside the rectangle: one colour.
        let fill = &img[(y0 * S + x0) * 3..][..3];
        for y in y0..=y1 {
            for x in x0..=x1 {
                assert_eq!(&img[(y * S + x) * 3..][..3], fill, "seed {seed}");
            }
        }
    }
}

/// Cutouts in the view's own colours: every rectangle wears a colour the
/// image already had (here one of its two tones, so a rectangle on the
/// other half shows), where the paper's uniform colours bring new ones.
#[test]
fn pixel_coloured_cutouts_wear_the_images_own_colours() {
    let tones = [[0.6f32, 0.1, 0.1], [0.3, 0.5, 0.9]];
    let cfg = AugmentConfig {
        max_cutouts: 4,
        cutout_pixel_color_prob: 1.0,
        ..Default::default()
    };
    let mut changed_any = 0;
    for seed in 0..20 {
        let orig = two_tone();
        let mut img = orig.clone();
        cutout_color(&mut img, S, S, &cfg, &mut SmallRng::seed_from_u64(seed));
        for px in img.chunks(3) {
            assert!(
                tones.iter().any(|t| px == t),
                "seed {seed}: new colour {px:?}"
            );
        }
        changed_any += usize::from(img != orig);
    }
    assert!(changed_any >= 10, "only {changed_any} of 20 views changed");
    let uniform = AugmentConfig {
        max_cutouts: 4,
        ..Default::default()
    };
    let mut a = two_tone();
    cutout_color(&mut a, S, S, &uniform, &mut SmallRng::seed_from_u64(3));
    assert!(
        a.chunks(3).any(|px| !tones.iter().any(|t| px == t)),
        "uniform cutouts bring new colours"
    );
    let bad = AugmentConfig {
        cutout_pixel_color_prob: 1.5,
        ..Default::default()
    };
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.contains("cutout_pixel_color_prob"), "{e}");
}

#[test]
fn random_convolution_changes_colours_not_geometry() {
    let mut changed_any = 0;
    for seed in 0..20 {
        let orig = two_tone();
        let mut img = orig.clone();
        random_convolution(&mut img, S, S, &mut SmallRng::seed_from_u64(seed));
        assert_eq!(img.len(), orig.len());
        assert!(
            img.iter().all(|v| (0.0..=1.0).contains(v)),
            "seed {seed}: out of range"
        );
        if img != orig {
            changed_any += 1;
        }
        // Away from the border and the colour edge, the image stays two
        // flat regions: pixels equal in the input are equal in the output.
        let a = &img[(10 * S + 4) * 3..][..3];
        let b = &img[(20 * S + 6) * 3..][..3];
        for (u, v) in a.iter().zip(b) {
            assert!((u - v).abs() < 1e-5, "seed {seed}: flat region not flat");
        }
    }
    assert!(
        changed_any >= 19,
        "random convolution changed only {changed_any}/20 images"
    );
}

#[test]
fn batch_views_are_seeded_and_thread_count_independent() {
    let n = 6;
    let mut batch = Vec::new();
    for _ in 0..n {
        batch.extend(two_tone());
    }
    let cfg = AugmentConfig::default();
    let a = augment_batch(&batch, n, S, S, &cfg, 42);
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let b = one.install(|| augment_batch(&batch, n, S, S, &cfg, 42));
    assert_eq!(a, b);
    assert_eq!(a.len(), batch.len());
    assert_ne!(a, augment_batch(&batch, n, S, S, &cfg, 43));
    assert_ne!(a, batch);
}
