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
  - file: book/rig
  - file: book/assignments/index
    sections:
      - file: book/assignments/edmd
      - file: book/assignments/dictionary
      - file: book/assignments/nmpc_tuning
      - file: book/assignments/significance
      - file: book/assignments/offset_free
  - file: book/teaching
  - file: book/reference/index
    sections:
      - file: book/reference/guide
      - file: book/reference/api_utilities
      - file: book/reference/api_plant_data
      - file: book/reference/api_models
      - file: book/reference/api_control_loop
      - file: book/reference/api_studies_course
      - file: book/reference/api_report_cli
      - file: book/reference/cli
  - file: book/execution
  - file: book/bibliography
