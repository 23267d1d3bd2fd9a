base: r4dyn-li
radar_input_doppler: false
radar_input_minpool: false
notes: {summary: 'table 3 I4: 4 sweeps t-3..t0 accumulated without Doppler compensation, no min-pooling'}
