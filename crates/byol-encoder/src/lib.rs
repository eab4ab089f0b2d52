#![doc = include_str!("../README.md")]

pub mod augment;
pub mod byol;
pub mod checkpoint;
pub mod conv;
pub mod dataset;
pub mod detect;
pub mod encoder;
pub mod error;
pub mod infer;
pub mod train;

pub use augment::{
    AugmentConfig, augment_batch, augment_batch_labelled, color_jitter, cutout_color, grayscale,
    random_convolution,
};
pub use byol::{Mlp, byol_loss, ema_tau, ema_update};
pub use dataset::{Dataset, DatasetManifest, ShardLabels, ShardWriter};
pub use detect::{
    BoxLoss, Detection, DetectionConfig, DetectionLoss, DetectionMetrics, GateRole, LossScale,
    MetricsAccumulator, Targets, decode, detection_loss, detection_loss_scaled, gate_size_px, giou,
    iou,
};
pub use encoder::{
    Encoder, EncoderConfig, GateEncoder, HEAD_CHANNELS, HeadOutputs, LEVELS, Neck, Pooling,
    STRIDES, adaptive_bin, images_to_tensor,
};
pub use error::{EncoderError, Result};
pub use train::{StepLosses, TrainConfig, Trainer, evaluate_detection};
