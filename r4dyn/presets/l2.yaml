base: r4dyn-l
data:
  supervision_mode: raw
notes: {summary: 'table 2 L2: L1 + L_r with raw points (every projected point of the 7 sweeps at its pixel)'}
