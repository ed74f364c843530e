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

Every name in a chapter's code links to its entry in the API reference
(sphinx-codeautolink, with one repair below). The ``quadtank-api`` directive
writes that reference, one folder of the package at a time, from the
docstrings. The ``quadtank-cli`` directive writes the command-line reference
from the argparse parsers themselves, so it is what ``--help`` prints, at the
width of the column. The book's own style sheet (``static/quadtank.css``)
makes wide tables fit the text column.
"""

import argparse
import os
from pathlib import Path

from docutils import nodes
from docutils.parsers.rst import Directive

#: Width of the help text [characters]: the code column of a page.
HELP_WIDTH = 79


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


def _subcommands(parser):
    for action in parser._actions:  # argparse keeps its subcommands only here
        if isinstance(action, argparse._SubParsersAction):
            yield from action.choices.items()


def _help(parser) -> str:
    saved = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(HELP_WIDTH)  # argparse wraps at the terminal's width
    try:
        return parser.format_help()
    finally:
        if saved is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = saved


class CommandLineReference(Directive):
    """``quadtank --help`` and every subcommand's ``--help``, each under its own heading."""

    has_content = False

    def run(self):
        from quadtank.cli.main import build_parser

        out = []
        todo = [("quadtank", build_parser())]
        while todo:
            name, parser = todo.pop(0)
            anchor = "cli-" + name.replace(" ", "-")
            rubric = nodes.rubric(text=name, ids=[anchor])
            out += [rubric, nodes.literal_block(text=_help(parser), language="text")]
            todo += [(f"{name} {sub}", p) for sub, p in _subcommands(parser)]
        return out


class ApiReference(Directive):
    """Every public module of one folder of the package (``quadtank-api core``), from its docstrings."""

    required_arguments = 1
    has_content = False

    def run(self):
        import importlib
        import pkgutil

        from docutils.statemachine import StringList

        package = importlib.import_module(f"quadtank.{self.arguments[0]}")
        names = [package.__name__] + sorted(
            f"{package.__name__}.{m.name}" for m in pkgutil.iter_modules(package.__path__)
            if not m.name.startswith("_"))
        lines = ["```{eval-rst}"]  # the docstrings are reStructuredText (numpydoc), not MyST
        for name in names:
            # each object once, where it is defined: a package's __all__ only re-exports
            lines += [f".. automodule:: {name}", "   :members:", "   :undoc-members:", "   :ignore-module-all:", ""]
        lines += ["```"]
        holder = nodes.container()
        self.state.nested_parse(StringList(lines, source=f"quadtank-api {self.arguments[0]}"), self.content_offset, holder)
        return holder.children


def _get(name: str):
    """The object a dotted name reaches (a module, then attributes), or None."""
    import importlib

    parts = name.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for attr in parts[cut:]:
            obj = getattr(obj, attr, None)
            if obj is None:
                return None
        return obj
    return None


def _resolve_reexport(app, env, node, contnode):
    """A docstring's or chapter's name of a re-export (``quadtank.plant.derivatives``, or
    ``derivatives`` inside :mod:`quadtank.plant.analysis`) links to where the object is defined."""
    target = node.get("reftarget", "").lstrip("~.")
    if node.get("refdomain") != "py" or not target.replace(".", "").isidentifier():
        return None
    domain = env.get_domain("py")
    parts = (node.get("py:module") or "").split(".")
    prefixes = [".".join(parts[:i]) for i in range(len(parts), 0, -1) if parts[0] == "quadtank"]
    candidates = [target] if target.startswith("quadtank.") else [f"{p}.{target}" for p in prefixes]
    for name in candidates:
        if name in domain.objects:
            found = [name]
        else:  # the documented object of that name that is the very object the name reaches
            obj = _get(name)
            leaf = "." + name.rpartition(".")[2]
            found = [full for full in domain.objects
                     if full.endswith(leaf) and _get(full) is obj] if obj is not None else []
            head = name.rpartition(".")[0]
            owner = _get(head)  # an attribute the class declares but does not hold (a dataclass field)
            home = f"{getattr(owner, '__module__', '')}.{getattr(owner, '__qualname__', '')}{leaf}"
            found = found or ([home] if home in domain.objects else [])
            # else the one documented object of that name below the name's package
            found = found or [full for full in domain.objects if full.endswith(leaf) and full.startswith(head + ".")]
        if len(found) == 1:
            return domain.resolve_xref(env, node["refdoc"], app.builder, node["reftype"], found[0], node, contnode)
    return None


def _style_sheet(app):
    app.config.html_static_path.append(str(Path(__file__).parent / "static"))


def _section_without_title(self, node):
    """sphinx-codeautolink 0.20 pops one title per section it leaves, and a notebook page has
    sections it never saw the title of (an empty stack raised IndexError): pop only what it pushed."""
    if self.title_stack:
        self.title_stack.pop()


def setup(app):
    from sphinx_codeautolink.extension import block

    block.CodeBlockAnalyser.depart_section = _section_without_title
    app.connect("builder-inited", _style_sheet)
    app.connect("missing-reference", _resolve_reexport)
    app.add_css_file("quadtank.css")
    app.add_directive("quadtank-cli", CommandLineReference)
    app.add_directive("quadtank-api", ApiReference)
    # html-page-context is emitted with emit_firstresult: a handler that runs later than one
    # returning a template name would never be called, so this one runs early (and returns None).
    app.connect("html-page-context", _dedupe_scripts, priority=100)
    app.connect("html-page-context", _notebook_download, priority=400)  # before the theme builds its buttons
    return {"parallel_read_safe": True, "parallel_write_safe": True}
