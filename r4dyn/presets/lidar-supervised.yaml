base: baseline
loss:
  velocity: false
data:
  radar_input: true
  lidar_supervision: true
notes: {summary: 'Lin et al. row: the radar-input network trained with L1 on the projected key-frame LiDAR only'}
