base: r4dyn-li
notes: {summary: 'table 3 I6: I5 + min-pool filtering (= r4dyn-li)'}
