"""Local Sphinx tweaks for the quadtank book.

sphinx-thebe 0.3.1 registers its configuration script once per read phase,
so every page would carry ``const THEBE_JS_URL = ...`` twice and log a
JavaScript ``SyntaxError``. This drops exact duplicates of inline scripts
from each page before it is written.
"""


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


def setup(app):
    # html-page-context is emitted with emit_firstresult: a handler that runs later than one
    # returning a template name would never be called, so this one runs early (and returns None).
    app.connect("html-page-context", _dedupe_scripts, priority=100)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
