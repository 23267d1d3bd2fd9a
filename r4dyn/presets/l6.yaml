base: r4dyn-l
notes: {summary: 'table 2 L6: L5 + depth-gradient preservation (= r4dyn-l)'}
