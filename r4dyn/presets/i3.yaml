base: i2
data:
  radar_supervision: true
notes: {summary: 'table 3 I3: I2 + weak radar supervision L_r'}
