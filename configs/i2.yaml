# R4Dyn preset 'i2' (paper tables 2-3 / section 4.1). Fields: r4dyn/train/config.py TrainConfig.
preset: i2
lr: 0.0002
betas:
- 0.9
- 0.999
batch_size: 16
epochs: 40
lr_step_epochs: 10
lr_gamma: 0.5
velocity_loss: true
smoothness_weight: 0.001
velocity_weight: 0.02
min_depth: 0.1
max_depth: 100.0
automask: true
radar_input: true
radar_supervision: false
radar_loss_weight: 0.2
radar_start_epoch: 30
radar_lr: 1.0e-05
radar_lr_step_epochs: 8
radar_supervision_mode: gradient
box_source: annotations
boxes_file: null
boxes_min_score: 0.0
radar_input_sweeps: 1
radar_input_doppler: true
radar_input_minpool: false
radar_percentage: 100.0
lidar_supervision: false
size_wh:
- 576
- 320
augment: true
day_clear_only: true
use_sweeps: false
seed: 0
num_workers: 0
checkpoint_every: 1000
pretrained_path: null
amp: false
amp_dtype: bf16
tensorboard: true
log_every: 10
image_every: 200
notes:
  summary: 'table 3 I2: I1 + 1 radar sweep (t0) as input, unfiltered'
  radar_input: 1 sweep t0, raw (no min-pooling)
