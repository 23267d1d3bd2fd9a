base: r4dyn-li
data:
  input_minpool: false
notes: {summary: 'table 3 I5: I4 + Doppler-compensated accumulation'}
