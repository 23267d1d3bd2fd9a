base: r4dyn-l
data:
  supervision_mode: box
notes: {summary: 'table 2 L3: L2 + points filtered with the GT boxes, at their pixel'}
