"""Local Sphinx tweaks for the quadtank book.

sphinx-thebe 0.3.1 registers its configuration script once per read phase,
so every page would carry ``const THEBE_JS_URL = ...`` twice and log a
JavaScript ``SyntaxError``. This drops exact duplicates of inline scripts
from each page before it is written.

Every chapter and assignment page also offers its notebook: the MyST source
converted to ``.ipynb`` at build time (without outputs, to be run again),
linked from the theme's download menu (sphinx-book-theme shows it when the
page context has ``ipynb_source``). The student edition's notebooks have the
solutions taken out, and an assignment's is the released one (its checks
stay with the instructor).
"""

from pathlib import Path


def _dedupe_scripts(app, pagename, templatename, context, doctree):
    scripts = context.get("script_files")
    if not scripts:
        return
    seen, unique = set(), []
    for js in scripts:
        # the same inline script arrives once with filename None and once with "": treat them alike
        key = (getattr(js, "filename", None) or "", tuple(sorted(getattr(js, "attributes", {}).items())))
        if key in seen:
            continue
        seen.add(key)
        unique.append(js)
    scripts[:] = unique


def _notebook_download(app, pagename, templatename, context, doctree):
    import jupytext
    import nbformat

    source = Path(app.env.doc2path(pagename))
    if source.suffix != ".md" or not source.read_text().startswith("---\njupytext:"):
        return
    student = bool(getattr(app.config, "hide_solutions", False))
    if student and source.parent.name == "assignments":
        from quadtank import course

        name = next((a.name for a in course.ASSIGNMENTS.values() if a.source == source.name), None)
        nb = course.student_notebook(name, book=source.parent) if name else jupytext.read(source)
    else:
        nb = jupytext.read(source)
        if student:
            from quadtank.course import strip_solutions

            for cell in nb.cells:
                if cell.cell_type == "markdown":
                    cell.source = strip_solutions(cell.source)
        nb.metadata.pop("jupytext", None)
    out = Path(app.outdir) / "_sources" / f"{pagename}.ipynb"
    out.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, str(out))
    context["ipynb_source"] = f"{pagename}.ipynb"


def setup(app):
    # html-page-context is emitted with emit_firstresult: a handler that runs later than one
    # returning a template name would never be called, so this one runs early (and returns None).
    app.connect("html-page-context", _dedupe_scripts, priority=100)
    app.connect("html-page-context", _notebook_download, priority=400)  # before the theme builds its buttons
    return {"parallel_read_safe": True, "parallel_write_safe": True}
