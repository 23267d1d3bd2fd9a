base: r4dyn-li
radar_input_minpool: false
notes: {summary: 'table 3 I5: I4 + Doppler-compensated accumulation'}
