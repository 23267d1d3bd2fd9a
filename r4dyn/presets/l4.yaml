base: r4dyn-l
data:
  supervision_mode: bilateral
notes: {summary: 'table 2 L4: L3 + duplication and bilateral expansion, L_r weighted by the association value'}
