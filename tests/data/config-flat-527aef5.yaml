# A config.yaml as r4dyn wrote it before the config tree (commit 527aef5, 2026-12-24): flat keys.
# tests/test_r4dyn_train.py reads it; do not regenerate.
preset: r4dyn-l
lr: 0.0002
betas:
- 0.9
- 0.999
batch_size: 2
epochs: 8
lr_step_epochs: 2
lr_gamma: 0.5
velocity_loss: true
smoothness_weight: 0.001
velocity_weight: 0.02
min_depth: 0.1
max_depth: 100.0
automask: true
radar_input: false
radar_supervision: true
radar_loss_weight: 0.02
radar_start_epoch: 6
radar_lr: 1.0e-05
radar_lr_step_epochs: 2
radar_loss_normalisation: supervised
radar_loss_scales: full
radar_reset_optimizer: false
radar_supervision_mode: gradient
box_source: annotations
boxes_file: null
boxes_min_score: 0.0
radar_input_sweeps: 4
radar_input_doppler: true
radar_input_minpool: true
radar_percentage: 100.0
lidar_supervision: false
radar_supervision_channel: RADAR_FRONT
radar_input_channel: RADAR_FRONT
size_wh:
- 128
- 64
augment: true
day_clear_only: true
use_sweeps: true
target_stride: 4
init_depth_m: 12.0
init_forward_m: 0.81
pretrained: null
init_from: null
median_scaling: false
seed: 3
num_workers: 0
checkpoint_every: 1000000000
keep_last: 3
pretrained_path: null
amp: false
amp_dtype: bf16
tensorboard: true
val_every: 50
val_samples: 16
log_every: 10
image_every: 200
notes:
  summary: baseline + weak radar supervision L_r (weight 0.2) from epoch 30 at lr
    1e-5 halved after 8 epochs
