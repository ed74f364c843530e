"""Print the book's single-page edition to a PDF with headless Chromium.

``scripts/book.sh`` builds ``_build/singlehtml`` (Sphinx's single-page
builder, from the same execution cache as the HTML, so nothing runs again)
and then calls this script, which serves that folder on 127.0.0.1, waits
until the bundled MathJax has typeset every formula and every image has
loaded, opens every solution, adds a table of contents and a page break
before each chapter, and prints A4 pages with page numbers and the PDF's
outline. The PDF is written atomically: an interrupted or failed print
leaves no partial file.

Usage: ``python scripts/pdf.py SINGLEHTML OUT.pdf [--chromium PATH]``
"""

import argparse
import functools
import http.server
import os
import signal
import sys
import tempfile
import threading
from pathlib import Path

#: How long the page may take to load and typeset [ms].
TIMEOUT_MS = 600_000

#: Run in the page before printing: solutions open, a contents list, a page break per chapter.
PREPARE = r"""() => {
  document.querySelectorAll('details').forEach(d => { d.open = true; });
  document.querySelectorAll('.toggle-hidden').forEach(e => e.classList.remove('toggle-hidden'));
  const chapters = [];
  for (const anchor of document.querySelectorAll('span[id^="document-"]')) {
    let el = anchor.nextElementSibling;
    while (el && !el.querySelector('h1, h2') && !/^H[12]$/.test(el.tagName)) el = el.nextElementSibling;
    const heading = el && (/^H[12]$/.test(el.tagName) ? el : el.querySelector('h1, h2'));
    if (!heading) continue;
    heading.id = heading.id || anchor.id + '-title';
    el.classList.add('quadtank-chapter');
    chapters.push([heading.id, heading.textContent.replace(/#$/, '').trim()]);
  }
  const nav = document.createElement('nav');
  nav.className = 'quadtank-contents';
  nav.innerHTML = '<h2>Contents</h2><ol>' + chapters.map(
    ([id, title]) => `<li><a href="#${id}">${title}</a></li>`).join('') + '</ol>';
  const first = document.querySelector('article.bd-article h1');
  first.after(nav);
  const style = document.createElement('style');
  style.textContent = `
    .quadtank-chapter { break-before: page; }
    .quadtank-contents { break-after: page; }
    .quadtank-contents ol { font-size: 1.1em; line-height: 1.8; }
    pre { white-space: pre-wrap; font-size: 0.78em; }
    #jb-print-docs-body { display: none !important; }
    article.bd-article h1 { display: block !important; }
    .headerlink { display: none !important; }`;
  document.head.appendChild(style);
  return chapters.length;
}"""


class _Handler(http.server.SimpleHTTPRequestHandler):
    """Serves the build, and its single page at ``/print.html``: Sphinx writes that page to
    ``book/intro.html`` but names its images and styles from the build's root."""

    page = None

    def do_GET(self):
        if self.path.split("?")[0] == "/print.html":
            body = self.page.read_bytes()
            self.send_response(200)
            self.send_header("Content-Type", "text/html; charset=utf-8")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)
            return
        super().do_GET()

    def log_message(self, *args):
        pass


def print_pdf(folder: Path, out: Path, chromium: str) -> int:
    """Print ``folder``'s single page to ``out``; return the number of chapters it holds."""
    from playwright.sync_api import sync_playwright

    handler = type("Handler", (_Handler,), {"page": next(folder.glob("**/intro.html"))})
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(handler, directory=str(folder)))
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(fd)
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, args=[
                "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--no-first-run"])
            try:
                tab = browser.new_page()
                tab.set_default_timeout(TIMEOUT_MS)
                tab.goto(f"http://127.0.0.1:{httpd.server_address[1]}/print.html", wait_until="load")
                tab.wait_for_function("() => window.MathJax && MathJax.startup && MathJax.startup.document")
                tab.evaluate("() => MathJax.startup.promise")
                tab.wait_for_function("() => [...document.images].every(i => i.complete && i.naturalWidth > 0)",
                                      timeout=60_000)
                chapters = tab.evaluate(PREPARE)
                tab.emulate_media(media="print")
                tab.pdf(path=tmp, format="A4", print_background=True, outline=True,
                        margin={"top": "18mm", "bottom": "18mm", "left": "16mm", "right": "16mm"},
                        display_header_footer=True, header_template="<span></span>",
                        footer_template='<div style="font-size:8px;width:100%;text-align:center">'
                                        '<span class="pageNumber"></span> / <span class="totalPages"></span></div>')
            finally:
                browser.close()
        os.replace(tmp, out)
    finally:
        Path(tmp).unlink(missing_ok=True)
        httpd.shutdown()
    return chapters


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("singlehtml", help="the single-page build (_build/singlehtml)")
    parser.add_argument("out", help="the PDF to write (_build/pdf/quadtank.pdf)")
    parser.add_argument("--chromium", default=os.environ.get("CHROMIUM", "/usr/bin/chromium"))
    args = parser.parse_args(argv)
    folder, out = Path(args.singlehtml), Path(args.out)
    if not any(folder.glob("**/intro.html")):
        print(f"error: {folder} holds no single-page build (book/intro.html)", file=sys.stderr)
        return 2
    if not Path(args.chromium).is_file():
        print(f"error: --chromium: {args.chromium} does not exist", file=sys.stderr)
        return 2
    out.parent.mkdir(parents=True, exist_ok=True)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # the temporary file is removed on the way out
    chapters = print_pdf(folder, out, args.chromium)
    print(f"== PDF of {chapters} chapters written to {out} ({out.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
