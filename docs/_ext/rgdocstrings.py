"""Sphinx glue for robustgrasp's docstrings (a local extension, loaded by ``conf.py``).

1. Public names: objects re-exported from private modules (``robustgrasp._bound.Bound`` ...)
   are documented, cross-referenced and shown under their public path (``robustgrasp.Bound``).
2. Google docstrings go through napoleon's parser, with two adaptations for docstrings written
   as plain text with maths in it:

   * ``|x|`` (an absolute value or a determinant) is RST substitution syntax; outside inline
     literals the bars are escaped so they print as bars;
   * napoleon reads the first line of a property or constant docstring as
     ``type: description``; here they are parsed like a method, so "True where ...: ..." stays
     a sentence;
   * grouped entries ("a, b: semi-axes") become one field per name (Sphinx would read "a," as
     the type of b).
3. A short cross-reference that does not resolve where it stands (``:class:`Contacts``` in
   ``robustgrasp.shapes``) is looked up as ``robustgrasp.<name>`` before it counts as broken.
"""

from __future__ import annotations

import importlib
import re

from sphinx.ext.napoleon.docstring import GoogleDocstring

PUBLIC_MODULES = ("robustgrasp", "robustgrasp.sim", "robustgrasp.plot")

# inline literals (``x`` or `x`), left untouched
_LITERAL = re.compile(r"(``.+?``|`[^`]+`)")
# a bar that opens or closes |x| in plain text (not a table rule, not an escaped bar)
_BAR = re.compile(r"(?<!\\)\|")


def _escape_bars(line: str) -> str:
    if line.lstrip().startswith(("+-", "|-", "+=")):
        return line
    parts = _LITERAL.split(line)
    return "".join(p if i % 2 else _BAR.sub(r"\\|", p) for i, p in enumerate(parts))


def _publish(app):
    for modname in PUBLIC_MODULES:
        mod = importlib.import_module(modname)
        names = getattr(mod, "__all__", None) or [n for n in vars(mod) if not n.startswith("_")]
        for name in names:
            obj = getattr(mod, name, None)
            owner = getattr(obj, "__module__", None)
            if isinstance(owner, str) and owner.startswith(modname + "._"):
                try:
                    obj.__module__ = modname
                except (AttributeError, TypeError):
                    pass


_NAME = r"[A-Za-z_*][\w*]*"
_GROUPED = re.compile(rf"^:(ivar|param|vartype|type) ({_NAME}(?:, {_NAME})+):(.*)$")


def _split_grouped(lines: list[str]) -> list[str]:
    out: list[str] = []
    i = 0
    while i < len(lines):
        m = _GROUPED.match(lines[i])
        if not m:
            out.append(lines[i])
            i += 1
            continue
        j = i + 1  # the field's continuation lines (indented)
        while j < len(lines) and lines[j].startswith(" ") and lines[j].strip():
            j += 1
        for n in m.group(2).split(", "):
            out.append(f":{m.group(1)} {n}:{m.group(3)}")
            out.extend(lines[i + 1 : j])
        i = j
    return out


def _process_docstring(app, what, name, obj, options, lines):
    lines[:] = [_escape_bars(line) for line in lines]
    kind = "method" if what in ("property", "attribute", "data") else what
    lines[:] = GoogleDocstring(lines, app.config, app, kind, name, obj, options).lines()
    lines[:] = _split_grouped(lines)


def _missing_reference(app, env, node, contnode):
    if node.get("refdomain") != "py" or node.get("_rg_retry"):
        return None
    target = node.get("reftarget", "")
    if not target or target.startswith(("robustgrasp.", ".")) or "." in target:
        return None
    domain = env.get_domain("py")
    node["_rg_retry"] = True
    try:
        return domain.resolve_xref(env, node["refdoc"], app.builder, node["reftype"],
                                   "robustgrasp." + target, node, contnode)
    finally:
        node["_rg_retry"] = False


def setup(app):
    app.connect("builder-inited", _publish)
    app.connect("autodoc-process-docstring", _process_docstring, priority=400)
    app.connect("missing-reference", _missing_reference)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
