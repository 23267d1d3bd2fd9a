base: baseline
data:
  radar_supervision: true
notes: {summary: 'baseline + weak radar supervision L_r (weight 0.2) from epoch 30 at lr 1e-5 halved after 8 epochs'}
