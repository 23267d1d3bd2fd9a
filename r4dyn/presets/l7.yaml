base: r4dyn-l
box_source: detector
notes: {summary: 'table 2 L7: L6 with 2-D boxes from a detector file (--set boxes_file=PATH)'}
