# R4Dyn preset 'monodepth2' (paper section 4.1). Fields: r4dyn/train/config.py TrainConfig.
preset: monodepth2
lr: 0.0002
betas:
- 0.9
- 0.999
batch_size: 16
epochs: 40
lr_step_epochs: 10
lr_gamma: 0.5
velocity_loss: false
smoothness_weight: 0.001
velocity_weight: 0.02
min_depth: 0.1
max_depth: 100.0
automask: true
median_scaling: true
radar_input: false
radar_supervision: false
radar_loss_weight: 0.2
radar_start_epoch: 30
radar_lr: 1.0e-05
radar_lr_step_epochs: 8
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
notes:
  summary: 'Monodepth2 protocol: photometric + smoothness, no velocity loss'
