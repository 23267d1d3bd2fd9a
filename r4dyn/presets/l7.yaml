base: r4dyn-l
data:
  box_source: detector
notes: {summary: 'table 2 L7: L6 with 2-D boxes from a detector file (--set data.boxes_file=PATH)'}
