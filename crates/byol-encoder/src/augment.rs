//! The paper's training augmentations, on f32 NHWC images in [0, 1].
//!
//! - **Random convolution** (Lee et al. 2020): a fresh random `k×k` kernel
//!   `3 → 3` (k ∈ {1, 3}, weights `N(0, 1/(3k²))`), applied to the whole
//!   image with zero padding, each output channel min–max rescaled to
//!   [0, 1], then blended with the original by a random `α ∈ [0, 1)`:
//!   colours, contrast and edges change, geometry does not.
//! - **Random cutout-color**: 1 to `max_cutouts` axis-aligned rectangles
//!   (sides between `min_cutout_px` and `max_cutout_px`) filled with a
//!   random colour each (or, for a share `cutout_pixel_color_prob` of
//!   them, off by default, the colour of a random pixel of the view: one
//!   of the scene's own colours).
//!
//! Neither is one of the test-time disturbances (hue shift, brightness,
//! blue boxes, random objects); those are never used for training.
//!
//! A third, off by default and not the paper's: **copy-paste of other
//! views** ([`augment_batch_labelled`], `AugmentConfig::paste_prob`), in
//! the spirit of CutMix (Yun et al. 2019) and simple copy-paste (Ghiasi et
//! al. 2021). Rectangles of other images of the batch are pasted at random
//! places, before the two augmentations above, and the detection labels
//! follow: a gate of the source whose box lies wholly inside the pasted
//! rectangle is a gate of the view (moved with it), a gate cut by the
//! rectangle's edge is a fragment and stays unlabelled (a negative), a gate
//! of the view the rectangle covers wholly is gone, one it covers by more
//! than half is marked occluded (ignored by the loss). The pieces of frames
//! it scatters are what the test's blue boxes resemble; nothing of the test
//! disturbances is rendered for it.
//!
//! One more of the same kind, off by default and not the paper's:
//! **backdrops behind the gates** (`AugmentConfig::backdrop_prob`), random
//! backgrounds for the objects to detect as in cut-paste-learn (Dwibedi et
//! al. 2017) and domain randomisation (Tobin et al. 2017). A gate whose
//! opening is wholly in the image (all four corners, none of it behind a
//! nearer gate) gets, with that probability, the pixels inside its opening
//! replaced by those of another image of the batch, from a random place of
//! it: the frame stays, what is seen through it changes. Gates of the view
//! seen through the opening are covered as by a pasted rectangle (gone when
//! the opening holds their whole box, occluded when more than half), and a
//! gate of the source whose whole box lands inside the opening is a gate of
//! the view. Nothing of the test disturbances is rendered for it; what
//! fills an opening is the dataset's own views.
//!
//! Two more, off by default and not the paper's: BYOL's own colour
//! augmentations (Grill et al. 2020, after SimCLR): **colour jitter**
//! (`AugmentConfig::color_jitter_prob`; brightness, contrast and saturation
//! factors drawn from `[1 − s, 1 + s]` and a hue rotation from
//! `[−jitter_hue, jitter_hue]` of the wheel, applied in that order, as
//! torchvision's `ColorJitter(0.4, 0.4, 0.2, 0.1)` in BYOL) and **random
//! grayscale** (`AugmentConfig::grayscale_prob`, the image replaced by its
//! luma, Rec. 601). They act on the whole image, before the random
//! convolution, and draw from a generator of their own, so with both
//! probabilities 0 a view is bit for bit what it was without them. BYOL's
//! hue range (a tenth of the wheel) is a fifth of the test's hue shift
//! (half the wheel); the grayscale views carry no hue at all.

use gate_render::GateTruth;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Settings of the augmentations.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AugmentConfig {
    /// Probability that a view gets the random convolution (default: 0.8).
    pub random_conv_prob: f32,
    /// Probability that a view gets cutout-color (default: 0.5).
    pub cutout_prob: f32,
    /// Most rectangles per view (default: 3).
    pub max_cutouts: usize,
    /// Smallest rectangle side in pixels (default: 4).
    pub min_cutout_px: usize,
    /// Largest rectangle side in pixels (default: 20).
    pub max_cutout_px: usize,
    /// Share of cutout rectangles filled with the colour of a random pixel
    /// of the view (as it is then, after the random convolution) instead
    /// of a uniformly random colour (default: 0, the paper's uniform
    /// colours). A rectangle then wears one of the scene's own colours —
    /// the floor's, a wall's, a gate's — so that a blob of a colour the
    /// gates wear is not always a gate.
    pub cutout_pixel_color_prob: f32,
    /// Probability that a view gets rectangles of other views of the batch
    /// pasted in ([`augment_batch_labelled`]; default: 0, off as in the
    /// paper; [`augment_batch`] never pastes).
    pub paste_prob: f32,
    /// Most pasted rectangles per view (default: 3).
    pub max_pastes: usize,
    /// Smallest pasted rectangle side in pixels (default: 8).
    pub min_paste_px: usize,
    /// Largest pasted rectangle side in pixels (default: 24).
    pub max_paste_px: usize,
    /// Probability that a gate whose opening is wholly in view gets
    /// another view of the batch behind it, the pixels inside its opening
    /// replaced (see the module docs; [`augment_batch_labelled`]; default:
    /// 0, off as in the paper; [`augment_batch`] never does it).
    pub backdrop_prob: f32,
    /// Probability that a view gets colour jitter (default: 0, off as in
    /// the paper; BYOL's is 0.8).
    pub color_jitter_prob: f32,
    /// Brightness jitter: the image is scaled by a factor drawn from
    /// `[1 − s, 1 + s]` (default: 0.4, BYOL's).
    pub jitter_brightness: f32,
    /// Contrast jitter: the image is blended with its mean grey by a factor
    /// drawn from `[1 − s, 1 + s]` (default: 0.4, BYOL's).
    pub jitter_contrast: f32,
    /// Saturation jitter: each pixel is blended with its luma by a factor
    /// drawn from `[1 − s, 1 + s]` (default: 0.2, BYOL's).
    pub jitter_saturation: f32,
    /// Largest hue rotation, as a fraction of the hue wheel, drawn from
    /// `[−h, h]` (default: 0.1, BYOL's; at most 0.5).
    pub jitter_hue: f32,
    /// Probability that a view is turned to grayscale (default: 0, off as
    /// in the paper; BYOL's is 0.2).
    pub grayscale_prob: f32,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        Self {
            random_conv_prob: 0.8,
            cutout_prob: 0.5,
            max_cutouts: 3,
            min_cutout_px: 4,
            max_cutout_px: 20,
            cutout_pixel_color_prob: 0.0,
            paste_prob: 0.0,
            max_pastes: 3,
            min_paste_px: 8,
            max_paste_px: 24,
            backdrop_prob: 0.0,
            color_jitter_prob: 0.0,
            jitter_brightness: 0.4,
            jitter_contrast: 0.4,
            jitter_saturation: 0.2,
            jitter_hue: 0.1,
            grayscale_prob: 0.0,
        }
    }
}

impl AugmentConfig {
    /// Checks the probabilities (in `[0, 1]`) and the jitter strengths
    /// (brightness, contrast and saturation in `[0, 1]`, hue in
    /// `[0, 0.5]`), naming the first field out of range.
    pub fn validate(&self) -> crate::error::Result<()> {
        let fields = [
            ("random_conv_prob", self.random_conv_prob, 1.0),
            ("cutout_prob", self.cutout_prob, 1.0),
            ("cutout_pixel_color_prob", self.cutout_pixel_color_prob, 1.0),
            ("paste_prob", self.paste_prob, 1.0),
            ("backdrop_prob", self.backdrop_prob, 1.0),
            ("color_jitter_prob", self.color_jitter_prob, 1.0),
            ("grayscale_prob", self.grayscale_prob, 1.0),
            ("jitter_brightness", self.jitter_brightness, 1.0),
            ("jitter_contrast", self.jitter_contrast, 1.0),
            ("jitter_saturation", self.jitter_saturation, 1.0),
            ("jitter_hue", self.jitter_hue, 0.5),
        ];
        for (name, v, hi) in fields {
            if !(v.is_finite() && (0.0..=hi).contains(&v)) {
                return Err(crate::error::EncoderError::Config {
                    field: name,
                    reason: format!("(augmentation) must be in [0, {hi}], got {v}"),
                });
            }
        }
        Ok(())
    }

    /// Whether colour jitter or grayscale can touch a view.
    fn colours(&self) -> bool {
        self.color_jitter_prob > 0.0 || self.grayscale_prob > 0.0
    }
}

/// Rec. 601 luma of a linear RGB pixel.
fn luma(p: &[f32]) -> f32 {
    0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2]
}

/// Rotates the hue of one RGB pixel in [0, 1] by `shift` of the wheel
/// (HSV, as torchvision's `adjust_hue`), in place.
fn rotate_hue(p: &mut [f32], shift: f32) {
    let (r, g, b) = (p[0], p[1], p[2]);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let c = max - min;
    if c <= 0.0 {
        return;
    }
    let h6 = if max == r {
        ((g - b) / c).rem_euclid(6.0)
    } else if max == g {
        (b - r) / c + 2.0
    } else {
        (r - g) / c + 4.0
    };
    let h6 = (h6 + 6.0 * shift).rem_euclid(6.0);
    let x = c * (1.0 - ((h6 % 2.0) - 1.0).abs());
    let (r1, g1, b1) = match h6 as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    p[0] = r1 + min;
    p[1] = g1 + min;
    p[2] = b1 + min;
}

/// Colour jitter of one `h×w×3` image in place: brightness, contrast,
/// saturation and hue, each by a factor drawn from `cfg`'s ranges, in
/// that order, clamped to [0, 1] after each (see the module docs).
pub fn color_jitter(img: &mut [f32], cfg: &AugmentConfig, rng: &mut SmallRng) {
    let mut factor = |s: f32| {
        if s > 0.0 {
            rng.random_range(1.0 - s..=1.0 + s)
        } else {
            1.0
        }
    };
    let (fb, fc, fs) = (
        factor(cfg.jitter_brightness),
        factor(cfg.jitter_contrast),
        factor(cfg.jitter_saturation),
    );
    let hue = if cfg.jitter_hue > 0.0 {
        rng.random_range(-cfg.jitter_hue..=cfg.jitter_hue)
    } else {
        0.0
    };
    // A factor of exactly 1 (strength 0) leaves the image as it is.
    if fb != 1.0 {
        for v in img.iter_mut() {
            *v = (*v * fb).clamp(0.0, 1.0);
        }
    }
    if fc != 1.0 {
        let n = (img.len() / 3).max(1) as f32;
        let mean = img.chunks_exact(3).map(luma).sum::<f32>() / n;
        for v in img.iter_mut() {
            *v = (mean + fc * (*v - mean)).clamp(0.0, 1.0);
        }
    }
    if fs != 1.0 {
        for p in img.chunks_exact_mut(3) {
            let y = luma(p);
            for v in p.iter_mut() {
                *v = (y + fs * (*v - y)).clamp(0.0, 1.0);
            }
        }
    }
    if hue != 0.0 {
        for p in img.chunks_exact_mut(3) {
            rotate_hue(p, hue);
        }
    }
}

/// Replaces every pixel of one `h×w×3` image by its luma, in place.
pub fn grayscale(img: &mut [f32]) {
    for p in img.chunks_exact_mut(3) {
        let y = luma(p);
        p.fill(y);
    }
}

/// Colour jitter and grayscale of view `i`, each with its probability,
/// from a generator of their own (nothing is drawn when both are off).
fn jitter_colours(img: &mut [f32], cfg: &AugmentConfig, seed: u64, i: usize) {
    if !cfg.colours() {
        return;
    }
    let mut rng = SmallRng::seed_from_u64(
        seed ^ 0x0C01_0B11_7EA5_E5ED ^ (i as u64).wrapping_mul(0xA24B_AED4_963E_E407),
    );
    if rng.random::<f32>() < cfg.color_jitter_prob {
        color_jitter(img, cfg, &mut rng);
    }
    if rng.random::<f32>() < cfg.grayscale_prob {
        grayscale(img);
    }
}

/// Applies a random `k×k` convolution to one `h×w×3` image in place
/// (see the module docs).
pub fn random_convolution(img: &mut [f32], h: usize, w: usize, rng: &mut SmallRng) {
    let k: usize = if rng.random::<bool>() { 1 } else { 3 };
    let std = (1.0 / (3.0 * (k * k) as f32)).sqrt();
    let normal = Normal::new(0.0f32, std).unwrap_or_else(|_| unreachable!("std > 0"));
    let kernel: Vec<f32> = (0..k * k * 3 * 3).map(|_| normal.sample(rng)).collect();
    let alpha: f32 = rng.random_range(0.0..1.0);
    let r = (k / 2) as isize;
    let mut out = vec![0f32; h * w * 3];
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0f32; 3];
            for ky in 0..k {
                let iy = y as isize + ky as isize - r;
                if iy < 0 || iy >= h as isize {
                    continue;
                }
                for kx in 0..k {
                    let ix = x as isize + kx as isize - r;
                    if ix < 0 || ix >= w as isize {
                        continue;
                    }
                    let p = &img[(iy as usize * w + ix as usize) * 3..][..3];
                    let kk = &kernel[(ky * k + kx) * 9..][..9];
                    for co in 0..3 {
                        acc[co] +=
                            kk[co * 3] * p[0] + kk[co * 3 + 1] * p[1] + kk[co * 3 + 2] * p[2];
                    }
                }
            }
            out[(y * w + x) * 3..][..3].copy_from_slice(&acc);
        }
    }
    for c in 0..3 {
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        for px in out.chunks_exact(3) {
            lo = lo.min(px[c]);
            hi = hi.max(px[c]);
        }
        let scale = if hi - lo > 1e-6 { 1.0 / (hi - lo) } else { 0.0 };
        for (o, i) in out.chunks_exact(3).zip(img.chunks_exact_mut(3)) {
            let v = (o[c] - lo) * scale;
            i[c] = alpha * i[c] + (1.0 - alpha) * v;
        }
    }
}

/// Fills 1 to `cfg.max_cutouts` random rectangles of one `h×w×3` image
/// with random colours, in place: uniformly random, or, for a share
/// `cfg.cutout_pixel_color_prob` of the rectangles, the colour of a random
/// pixel of the image (with that share 0 no draw is added, so the
/// rectangles are bit for bit those of the paper's cutout-color).
pub fn cutout_color(img: &mut [f32], h: usize, w: usize, cfg: &AugmentConfig, rng: &mut SmallRng) {
    let n = rng.random_range(1..=cfg.max_cutouts.max(1));
    let lo = cfg.min_cutout_px.max(1);
    let hi = cfg.max_cutout_px.max(lo);
    for _ in 0..n {
        let rw = rng.random_range(lo..=hi).min(w);
        let rh = rng.random_range(lo..=hi).min(h);
        let x0 = rng.random_range(0..=w - rw);
        let y0 = rng.random_range(0..=h - rh);
        let p = cfg.cutout_pixel_color_prob;
        let color: [f32; 3] = if p > 0.0 && rng.random::<f32>() < p {
            let k = (rng.random_range(0..h) * w + rng.random_range(0..w)) * 3;
            [img[k], img[k + 1], img[k + 2]]
        } else {
            [rng.random(), rng.random(), rng.random()]
        };
        for y in y0..y0 + rh {
            for x in x0..x0 + rw {
                img[(y * w + x) * 3..][..3].copy_from_slice(&color);
            }
        }
    }
}

/// One augmented view of every image of an `[n, h, w, 3]` batch; image `i`
/// draws from a generator seeded by `(seed, i)`, so the result does not
/// depend on the thread count. Colour jitter and grayscale (when on), random
/// convolution and cutout-color: `cfg.paste_prob` and `cfg.backdrop_prob`
/// are ignored (both need the labels, [`augment_batch_labelled`]).
pub fn augment_batch(
    images: &[f32],
    n: usize,
    h: usize,
    w: usize,
    cfg: &AugmentConfig,
    seed: u64,
) -> Vec<f32> {
    let mut out = images.to_vec();
    let len = h * w * 3;
    out.par_chunks_mut(len)
        .take(n)
        .enumerate()
        .for_each(|(i, img)| {
            jitter_colours(img, cfg, seed, i);
            convolve_and_cut(img, h, w, cfg, image_rng(seed, i));
        });
    out
}

fn image_rng(seed: u64, i: usize) -> SmallRng {
    SmallRng::seed_from_u64(seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

fn convolve_and_cut(img: &mut [f32], h: usize, w: usize, cfg: &AugmentConfig, mut rng: SmallRng) {
    if rng.random::<f32>() < cfg.random_conv_prob {
        random_convolution(img, h, w, &mut rng);
    }
    if rng.random::<f32>() < cfg.cutout_prob {
        cutout_color(img, h, w, cfg, &mut rng);
    }
}

/// One augmented view of every image of an `[n, h, w, 3]` batch with its
/// detection labels: each gate whose opening is wholly in view gets, with
/// probability `cfg.backdrop_prob`, another image of the batch behind it;
/// then with probability `cfg.paste_prob` 1 to `cfg.max_pastes`
/// rectangles of other images of the batch are pasted in (labels moved,
/// cut or covered as the module docs say); then the view gets
/// [`augment_batch`]'s colour jitter, grayscale, random convolution and
/// cutout-color, drawn exactly as there (backdrops and pastes draw from
/// generators of their own, so with both probabilities 0 the images equal
/// [`augment_batch`]'s bit for bit and the labels are `truth`'s).
/// Independent of the thread count.
///
/// # Panics
/// If `images` holds fewer than `n` images of `h × w × 3` or `truth` has
/// fewer than `n` entries.
pub fn augment_batch_labelled(
    images: &[f32],
    truth: &[Vec<GateTruth>],
    n: usize,
    h: usize,
    w: usize,
    cfg: &AugmentConfig,
    seed: u64,
) -> (Vec<f32>, Vec<Vec<GateTruth>>) {
    let len = h * w * 3;
    assert!(
        images.len() >= n * len && truth.len() >= n,
        "augment_batch_labelled: {n} images of {h}×{w}×3 need {} floats and {n} label lists, got {} and {}",
        n * len,
        images.len(),
        truth.len()
    );
    let mut out = images[..n * len].to_vec();
    let mut labels: Vec<Vec<GateTruth>> = truth[..n].to_vec();
    out.par_chunks_mut(len)
        .zip(labels.par_iter_mut())
        .enumerate()
        .for_each(|(i, (img, lab))| {
            if cfg.backdrop_prob > 0.0 && n > 1 {
                let mut rng = SmallRng::seed_from_u64(
                    seed ^ 0xBAC4_D809_5EED_F1E1 ^ (i as u64).wrapping_mul(0xA076_1D64_78BD_642F),
                );
                backdrops(img, lab, images, truth, i, n, h, w, cfg, &mut rng);
            }
            if cfg.paste_prob > 0.0 && n > 1 {
                let mut rng = SmallRng::seed_from_u64(
                    seed ^ 0xC0FF_EE00_D15E_A5E5 ^ (i as u64).wrapping_mul(0xD6E8_FEB8_6659_FD93),
                );
                if rng.random::<f32>() < cfg.paste_prob {
                    let pastes = rng.random_range(1..=cfg.max_pastes.max(1));
                    for _ in 0..pastes {
                        let j = (i + rng.random_range(1..n)) % n;
                        paste_one(
                            img,
                            lab,
                            &images[j * len..][..len],
                            &truth[j],
                            h,
                            w,
                            cfg,
                            &mut rng,
                        );
                    }
                }
            }
            jitter_colours(img, cfg, seed, i);
            convolve_and_cut(img, h, w, cfg, image_rng(seed, i));
        });
    (out, labels)
}

/// Whether pixel centre `p` lies in the convex quadrilateral `q` (either
/// winding; on an edge counts as inside).
fn in_quad(q: &[glam::Vec2; 4], p: glam::Vec2) -> bool {
    let mut sign = 0.0f32;
    for k in 0..4 {
        let (a, b) = (q[k], q[(k + 1) % 4]);
        let c = (b - a).perp_dot(p - a);
        if c != 0.0 {
            if sign * c < 0.0 {
                return false;
            }
            sign = c;
        }
    }
    true
}

/// Share of the pixel centres of box `b` inside quad `q` (`None` when the
/// box holds no pixel centre).
fn share_in_quad(q: &[glam::Vec2; 4], b: [f32; 4]) -> Option<f32> {
    let (x0, y0) = ((b[0] - 0.5).ceil().max(0.0), (b[1] - 0.5).ceil().max(0.0));
    let (x1, y1) = ((b[2] - 0.5).ceil(), (b[3] - 0.5).ceil());
    let (mut all, mut inside) = (0usize, 0usize);
    let mut y = y0;
    while y < y1 {
        let mut x = x0;
        while x < x1 {
            all += 1;
            inside += usize::from(in_quad(q, glam::Vec2::new(x + 0.5, y + 0.5)));
            x += 1.0;
        }
        y += 1.0;
    }
    (all > 0).then(|| inside as f32 / all as f32)
}

/// The pixel bounds `[x0, y0, x1, y1)` of gate `g`'s opening when it lies
/// wholly in an `h × w` image, in front of the camera, not occluded, and
/// covers at least 2 × 2 px.
fn opening_in_view(g: &GateTruth, h: usize, w: usize) -> Option<[usize; 4]> {
    let (wf, hf) = (w as f32, h as f32);
    let inside = g
        .corners_px
        .iter()
        .all(|c| c.is_finite() && (0.0..=wf).contains(&c.x) && (0.0..=hf).contains(&c.y));
    if !(g.in_frame && g.corners_in_front && !g.occluded && inside) {
        return None;
    }
    let xs = g.corners_px.map(|c| c.x);
    let ys = g.corners_px.map(|c| c.y);
    let lo = |v: [f32; 4]| v.iter().copied().fold(f32::INFINITY, f32::min).floor() as usize;
    let hi = |v: [f32; 4], n: usize| {
        (v.iter().copied().fold(f32::NEG_INFINITY, f32::max).ceil() as usize).min(n)
    };
    let b = [lo(xs), lo(ys), hi(xs, w), hi(ys, h)];
    (b[2] >= b[0] + 2 && b[3] >= b[1] + 2).then_some(b)
}

/// Backdrops behind the gates of view `i` (labels `lab`, its own truth
/// so far): see the module docs.
#[allow(clippy::too_many_arguments)]
fn backdrops(
    img: &mut [f32],
    lab: &mut Vec<GateTruth>,
    images: &[f32],
    truth: &[Vec<GateTruth>],
    i: usize,
    n: usize,
    h: usize,
    w: usize,
    cfg: &AugmentConfig,
    rng: &mut SmallRng,
) {
    let len = h * w * 3;
    let own = lab.clone();
    for g in &own {
        let Some([bx0, by0, bx1, by1]) = opening_in_view(g, h, w) else {
            continue;
        };
        // Covered by an earlier backdrop: nothing of it is left to fill.
        let still = lab
            .iter()
            .any(|o| o.gate == g.gate && o.bbox_px == g.bbox_px && !o.occluded);
        if !still || rng.random::<f32>() >= cfg.backdrop_prob {
            continue;
        }
        let opening = [bx0 as f32, by0 as f32, bx1 as f32, by1 as f32];
        // A nearer gate over the opening would be painted over: leave it.
        let nearer = own
            .iter()
            .any(|o| o.in_frame && o.depth_m < g.depth_m && overlap_area(o.bbox_px, opening) > 0.0);
        if nearer {
            continue;
        }
        let j = (i + rng.random_range(1..n)) % n;
        let (bw, bh) = (bx1 - bx0, by1 - by0);
        let (sx, sy) = (rng.random_range(0..=w - bw), rng.random_range(0..=h - bh));
        let src = &images[j * len..][..len];
        let q = &g.corners_px;
        for y in by0..by1 {
            for x in bx0..bx1 {
                if in_quad(q, glam::Vec2::new(x as f32 + 0.5, y as f32 + 0.5)) {
                    let s = ((sy + y - by0) * w + sx + x - bx0) * 3;
                    img[(y * w + x) * 3..][..3].copy_from_slice(&src[s..s + 3]);
                }
            }
        }
        // The view's gates seen through the opening.
        lab.retain_mut(|o| {
            if !o.in_frame || (o.gate == g.gate && o.bbox_px == g.bbox_px) {
                return true;
            }
            match share_in_quad(q, o.bbox_px) {
                Some(s) if s >= 1.0 => false,
                Some(s) => {
                    if s > 0.5 {
                        o.occluded = true;
                    }
                    true
                }
                None => true,
            }
        });
        // Whole gates of the source that land inside the opening.
        let (tx, ty) = (bx0 as f32 - sx as f32, by0 as f32 - sy as f32);
        let (wf, hf) = (w as f32, h as f32);
        for s in &truth[j] {
            let [x0, y0, x1, y1] = s.bbox_px;
            let interior = x0 > 0.0 && y0 > 0.0 && x1 < wf && y1 < hf;
            let moved = [x0 + tx, y0 + ty, x1 + tx, y1 + ty];
            let corners = [
                glam::Vec2::new(moved[0], moved[1]),
                glam::Vec2::new(moved[2], moved[1]),
                glam::Vec2::new(moved[2], moved[3]),
                glam::Vec2::new(moved[0], moved[3]),
            ];
            if s.in_frame && interior && corners.iter().all(|&c| in_quad(q, c)) {
                lab.push(translated(s, tx, ty, w, h));
            }
        }
    }
}

/// Pastes one random rectangle of `src` (labels `src_truth`) into `img`
/// (labels `lab`) at a random place.
#[allow(clippy::too_many_arguments)]
fn paste_one(
    img: &mut [f32],
    lab: &mut Vec<GateTruth>,
    src: &[f32],
    src_truth: &[GateTruth],
    h: usize,
    w: usize,
    cfg: &AugmentConfig,
    rng: &mut SmallRng,
) {
    let lo = cfg.min_paste_px.max(1);
    let hi = cfg.max_paste_px.max(lo);
    let rw = rng.random_range(lo..=hi).min(w);
    let rh = rng.random_range(lo..=hi).min(h);
    let (sx, sy) = (rng.random_range(0..=w - rw), rng.random_range(0..=h - rh));
    let (dx, dy) = (rng.random_range(0..=w - rw), rng.random_range(0..=h - rh));
    for y in 0..rh {
        let s = ((sy + y) * w + sx) * 3;
        let d = ((dy + y) * w + dx) * 3;
        img[d..d + rw * 3].copy_from_slice(&src[s..s + rw * 3]);
    }
    let dst_rect = [dx as f32, dy as f32, (dx + rw) as f32, (dy + rh) as f32];
    // The view's own gates under the rectangle.
    lab.retain_mut(|g| {
        if !g.in_frame {
            return true;
        }
        let covered = overlap_area(g.bbox_px, dst_rect);
        let area = box_area(g.bbox_px);
        if area > 0.0 && covered >= area {
            return false;
        }
        if covered > 0.5 * area {
            g.occluded = true;
        }
        true
    });
    // Whole gates of the source inside the rectangle, moved with it.
    let src_rect = [sx as f32, sy as f32, (sx + rw) as f32, (sy + rh) as f32];
    let (tx, ty) = (dx as f32 - sx as f32, dy as f32 - sy as f32);
    let (wf, hf) = (w as f32, h as f32);
    for g in src_truth {
        let [x0, y0, x1, y1] = g.bbox_px;
        let interior = x0 > 0.0 && y0 > 0.0 && x1 < wf && y1 < hf;
        let inside =
            x0 >= src_rect[0] && y0 >= src_rect[1] && x1 <= src_rect[2] && y1 <= src_rect[3];
        if g.in_frame && interior && inside {
            lab.push(translated(g, tx, ty, w, h));
        }
    }
}

/// Gate `g` of an `h × w` image moved by `(tx, ty)` pixels with the pixels
/// it sits on.
fn translated(g: &GateTruth, tx: f32, ty: f32, w: usize, h: usize) -> GateTruth {
    let mut m = *g;
    let [x0, y0, x1, y1] = g.bbox_px;
    m.bbox_px = [x0 + tx, y0 + ty, x1 + tx, y1 + ty];
    for c in &mut m.corners_px {
        c.x += tx;
        c.y += ty;
    }
    m.center_normalized.x += 2.0 * tx / w as f32;
    m.center_normalized.y += 2.0 * ty / h as f32;
    m
}

fn box_area(b: [f32; 4]) -> f32 {
    (b[2] - b[0]).max(0.0) * (b[3] - b[1]).max(0.0)
}

fn overlap_area(a: [f32; 4], b: [f32; 4]) -> f32 {
    box_area([
        a[0].max(b[0]),
        a[1].max(b[1]),
        a[2].min(b[2]),
        a[3].min(b[3]),
    ])
}
