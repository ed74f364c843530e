format: jb-book
root: book/intro
chapters:
  - file: book/plant
  - file: book/identification
  - file: book/nmpc
  - file: book/bibliography
