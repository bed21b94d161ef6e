"""A small document model rendered both as Markdown and as a self-contained HTML page.

Blocks: headings, paragraphs (plain text), bullet lists, tables, pictures (PNG files) and links.
The Markdown refers to pictures and links by path relative to the report's folder; the HTML
embeds every picture as a base64 data URI (no external image references) and keeps links
(videos) relative, so the page can be moved together with the folder it links into.
"""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote

from manidp.errors import FileAccessError, InvalidInputError

STYLE = """
body { font-family: system-ui, sans-serif; max-width: 1180px; margin: 2em auto; padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.88em; }
th, td { border: 1px solid #bbb; padding: 3px 7px; text-align: center; }
th { background: #eee; } td:first-child, th:first-child { text-align: left; }
figure { margin: 1em 0; } figcaption { font-size: 0.85em; color: #555; }
img { max-width: 100%; } .notrun { color: #999; }
"""


@dataclass
class Doc:
    """An ordered list of blocks; `root` is the folder that relative picture/link paths start from."""

    root: Path
    title: str
    blocks: list[tuple[str, object]] = field(default_factory=list)

    def heading(self, text: str, level: int = 2) -> None:
        if not 1 <= level <= 4:
            raise InvalidInputError(f"heading level must be 1..4, got {level}")
        self.blocks.append(("heading", (level, text)))

    def para(self, text: str) -> None:
        self.blocks.append(("para", text))

    def bullets(self, items: list[str]) -> None:
        if items:
            self.blocks.append(("bullets", list(items)))

    def table(self, header: list[str], rows: list[list[str]]) -> None:
        bad = [i for i, r in enumerate(rows) if len(r) != len(header)]
        if bad:
            raise InvalidInputError(f"table rows {bad} do not have {len(header)} cells like the header")
        self.blocks.append(("table", (list(header), [list(r) for r in rows])))

    def picture(self, rel_path: str, caption: str) -> None:
        """A PNG at root / rel_path (it must exist when the HTML is rendered)."""
        self.blocks.append(("picture", (rel_path, caption)))

    def links(self, items: list[tuple[str, str]]) -> None:
        """(text, relative href) pairs, shown as a list."""
        if items:
            self.blocks.append(("links", list(items)))

    # ------------------------------------------------------------------ renderers
    def markdown(self) -> str:
        out = [f"# {self.title}", ""]
        for kind, value in self.blocks:
            if kind == "heading":
                level, text = value
                out += ["#" * level + " " + text, ""]
            elif kind == "para":
                out += [str(value), ""]
            elif kind == "bullets":
                out += [f"- {item}" for item in value] + [""]
            elif kind == "table":
                header, rows = value
                cell = lambda s: str(s).replace("|", "\\|")  # noqa: E731
                out.append("| " + " | ".join(cell(h) for h in header) + " |")
                out.append("|" + "---|" * len(header))
                out += ["| " + " | ".join(cell(c) for c in r) + " |" for r in rows]
                out.append("")
            elif kind == "picture":
                rel, caption = value
                out += [f"![{Path(rel).stem}]({quote(rel)})", "", f"*{caption}*", ""]
            elif kind == "links":
                out += [f"- [{text}]({quote(href)})" for text, href in value] + [""]
        return "\n".join(out).rstrip() + "\n"

    def html(self) -> str:
        esc = html.escape
        out = [
            "<!DOCTYPE html>",
            '<html lang="en"><head><meta charset="utf-8">',
            f"<title>{esc(self.title)}</title><style>{STYLE}</style></head><body>",
            f"<h1>{esc(self.title)}</h1>",
        ]
        for kind, value in self.blocks:
            if kind == "heading":
                level, text = value
                out.append(f"<h{level}>{esc(text)}</h{level}>")
            elif kind == "para":
                out.append(f"<p>{esc(str(value))}</p>")
            elif kind == "bullets":
                out.append("<ul>" + "".join(f"<li>{esc(i)}</li>" for i in value) + "</ul>")
            elif kind == "table":
                header, rows = value
                out.append("<table><tr>" + "".join(f"<th>{esc(h)}</th>" for h in header) + "</tr>")
                for r in rows:
                    cells = "".join(
                        f'<td class="notrun">{esc(c)}</td>' if c == "not run" else f"<td>{esc(c)}</td>"
                        for c in r
                    )
                    out.append(f"<tr>{cells}</tr>")
                out.append("</table>")
            elif kind == "picture":
                rel, caption = value
                out.append(
                    f'<figure><img alt="{esc(caption)}" src="{self._data_uri(rel)}">'
                    f"<figcaption>{esc(caption)}</figcaption></figure>"
                )
            elif kind == "links":
                items = "".join(
                    f'<li><a href="{esc(quote(href))}">{esc(text)}</a></li>' for text, href in value
                )
                out.append(f"<ul>{items}</ul>")
        out.append("</body></html>")
        return "\n".join(out) + "\n"

    def _data_uri(self, rel: str) -> str:
        path = self.root / rel
        try:
            data = path.read_bytes()
        except OSError as err:
            raise FileAccessError(f"picture {path} of the report cannot be read ({err})") from err
        return "data:image/png;base64," + base64.b64encode(data).decode("ascii")
