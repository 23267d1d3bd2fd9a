base: baseline
notes: {summary: 'table 3 I1: RGB only (the baseline)'}
