# Student edition of the quadtank book: every exercise solution removed (sphinx-exercise's
# hide_solutions). scripts/student.sh builds it from the same sources, reading the chapters the
# last scripts/book.sh run executed from their cache, so nothing is executed twice.
title: "quadtank: identification and NMPC of the quadruple-tank process (student edition)"
author: The quadtank developers
copyright: "2026"
only_build_toc_files: true
exclude_patterns: [_build, .venv, .pytest_cache, "**.ipynb_checkpoints", tests, benchmarks, README.md]

execute:
  # the chapters scripts/book.sh executed, read back from its cache
  execute_notebooks: cache
  cache: _build/.jupyter_cache
  timeout: 1800
  allow_errors: false

bibtex_bibfiles:
  - references.bib

parse:
  myst_enable_extensions: [amsmath, dollarmath, colon_fence, deflist, substitution]

html:
  use_issues_button: false
  use_repository_button: false
  use_edit_page_button: false

launch_buttons:
  notebook_interface: classic
  thebe: false

sphinx:
  recursive_update: true
  extra_extensions:
    - sphinx_exercise
    - sphinx-mathjax-offline
    - quadtank_sphinx
    - sphinx.ext.autodoc
    - sphinx.ext.napoleon
    - sphinx_codeautolink
  local_extensions:
    quadtank_sphinx: book/_ext
  config:
    numfig: true
    numfig_secnum_depth: 1
    bibtex_reference_style: author_year
    html_show_copyright: false
    html_context:
      default_mode: light
    suppress_warnings: ["mystnb.unknown_mime_type"]
    nb_merge_streams: true
    # the API reference: numpydoc docstrings, signatures without their annotations
    autodoc_typehints: none
    autodoc_member_order: bysource
    maximum_signature_line_length: 72
    napoleon_google_docstring: false
    napoleon_numpy_docstring: true
    napoleon_use_param: false
    napoleon_use_rtype: false
    # a chapter's code cells read as one program: a name a cell defines links in the next ones
    codeautolink_concat_default: true
    # a type named in a docstring that is not the package's own (numpy.ndarray, "float [cm]") is
    # text: this offline build has no other project's inventory to link it to
    nitpick_ignore_regex:
      - ["py:class", "(?!quadtank\\.).*"]
      - ["py:(mod|func|meth|data|attr)", "(numpy|scipy|casadi|torch|optuna|pandas|signal|os|dask|asyncio|asyncua)(\\..*)?"]
    hide_solutions: true
    # no page's MyST source is copied into _sources or linked: a source holds every solution block
    # (the download menu offers the notebook, its solutions taken out, instead)
    html_copy_source: false
    html_show_sourcelink: false
