base: r4dyn-l
data:
  supervision_mode: binary
notes: {summary: 'table 2 L5: L4 + binary map W, target = radar depth'}
