base: baseline
loss:
  velocity: false
eval:
  median_scaling: true
notes: {summary: 'Monodepth2 protocol: photometric + smoothness, no velocity loss, median-scaled evaluation (M*)'}
