# R4Dyn preset 'r4dyn-li' (paper section 4.1). Fields: r4dyn/train/config.py TrainConfig.
preset: r4dyn-li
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
radar_supervision: true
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
  summary: R4Dyn-L + radar as input (RadarDepthNet late fusion)
  radar_supervision: 'L_r (weight 0.2) from radar_start_epoch 30, 7 sweeps t-3..t+3; lr then radar_lr
    1e-5 halved every 8 epochs (see r4dyn/train/loop.py)'
  radar_input: 'RadarDepthNet fed sample radar_image (4 sweeps t-3..t0, min-pooled, metres; all-zero
    pixels = no radar point)'
