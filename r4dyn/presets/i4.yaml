base: r4dyn-li
data:
  input_doppler: false
  input_minpool: false
notes: {summary: 'table 3 I4: 4 sweeps t-3..t0 accumulated without Doppler compensation, no min-pooling'}
