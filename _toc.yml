format: jb-book
root: book/intro
chapters:
  - file: book/theory
  - file: book/plant
  - file: book/identification
  - file: book/generalisation
  - file: book/collocation
  - file: book/nmpc
  - file: book/statistics
  - file: book/robustness
  - file: book/offsetfree
  - file: book/nonminimum
  - file: book/nonminimum_study
  - file: book/assignments/index
    sections:
      - file: book/assignments/edmd
      - file: book/assignments/dictionary
      - file: book/assignments/nmpc_tuning
      - file: book/assignments/significance
      - file: book/assignments/offset_free
  - file: book/teaching
  - file: book/execution
  - file: book/bibliography
