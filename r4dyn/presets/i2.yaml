base: baseline
data:
  radar_input: true
  input_sweeps: 1
  input_minpool: false
notes: {summary: 'table 3 I2: I1 + 1 radar sweep (t0) as input, unfiltered'}
