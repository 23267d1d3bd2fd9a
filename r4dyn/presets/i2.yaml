base: baseline
radar_input: true
radar_input_sweeps: 1
radar_input_minpool: false
notes: {summary: 'table 3 I2: I1 + 1 radar sweep (t0) as input, unfiltered'}
