base: r4dyn-l
data:
  radar_input: true
notes: {summary: 'R4Dyn-L + radar input (late fusion; 4 sweeps t-3..t0, min-pooled)'}
