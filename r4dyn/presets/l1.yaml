base: baseline
notes: {summary: 'table 2 L1: the baseline'}
