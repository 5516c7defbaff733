"""Sphinx configuration of the dampstab documentation (built by .ci/run with -W)."""

from __future__ import annotations

import importlib.metadata

project = "dampstab"
author = "the dampstab developers"
copyright = "2026, the dampstab developers"
release = importlib.metadata.version("dampstab")
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_parser",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
autosummary_generate = True
templates_path = ["_templates"]
autodoc_typehints = "none"  # numpydoc renders the types of the docstrings
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath"]
html_theme = "pydata_sphinx_theme"
html_title = "dampstab"
html_static_path: list[str] = []
# the documentation is built offline: no intersphinx inventories are fetched
# numpydoc renames the citations of References sections; those the text does not cite are
# listed all the same (a References section is a reading list, not only footnotes)
suppress_warnings = ["ref.citation"]


def _private_reexports() -> dict[str, dict[str, list[str]]]:
    """Per public module, the names of its ``__all__`` defined in a private module
    (``dampstab.integrators.METHODS`` from ``_base``): documented on the public module's
    page, where users import them from. Names defined in a public module are documented
    there only."""
    import ast
    import importlib
    import inspect
    import pkgutil

    import dampstab

    def private(name: str) -> bool:
        return any(part.startswith("_") for part in name.split("."))

    def assigned(module: object) -> set[str]:
        try:
            tree = ast.parse(inspect.getsource(module))
        except (OSError, TypeError):
            return set()
        names = set()
        for statement in tree.body:
            targets = getattr(statement, "targets", None) or [getattr(statement, "target", None)]
            names |= {t.id for t in targets if isinstance(t, ast.Name)}
        return names

    modules = ["dampstab"] + [
        info.name
        for info in pkgutil.walk_packages(dampstab.__path__, "dampstab.")
        if not private(info.name)
    ]
    found: dict[str, dict[str, list[str]]] = {name: {} for name in modules}
    # object -> (its name, kind, home module or None, the public modules exporting it)
    exported: dict[int, tuple[str, str, str | None, list[str]]] = {}
    for name in modules:
        module = importlib.import_module(name)
        for item in getattr(module, "__all__", ()):
            obj = getattr(module, item)
            if inspect.ismodule(obj):
                continue
            home = getattr(obj, "__module__", None) if callable(obj) else None
            if callable(obj) and home is not None and private(home):
                kind = "classes" if inspect.isclass(obj) else "functions"
            elif not callable(obj) and item not in assigned(module):
                kind = "data"  # a constant imported from a private module
            else:
                continue
            exported.setdefault(id(obj), (item, kind, home, []))[3].append(name)
    for item, kind, home, exporters in exported.values():
        # the public module nearest its home (Force: particles.forces, not particles), else
        # the deepest module exporting it
        near = [m for m in exporters if home and (home + ".").startswith(m + ".")]
        page = max(near or exporters, key=len)
        found[page].setdefault(kind, []).append(item)
    return found


autosummary_context = {"reexports": _private_reexports()}


def _resolve_reexports(app, env, node, contnode):  # noqa: ANN001, ANN202
    """Resolve a reference to a re-exported name (``dampstab.classify``,
    ``dampstab.integrators.METHODS``, a short ``max_stable_step``) to where it is
    documented: its defining module, or else the one documented object of that name under
    the reference's package."""
    if node.get("refdomain") != "py":
        return None
    from sphinx.util.nodes import make_refnode

    domain = env.get_domain("py")
    target = node["reftarget"]
    objects = domain.objects
    candidates = []
    if target.startswith("dampstab"):
        import importlib

        module_name, _, attribute = target.rpartition(".")
        try:
            obj = getattr(importlib.import_module(module_name), attribute)
            candidates.append(f"{obj.__module__}.{obj.__qualname__}")
        except (ImportError, AttributeError, ValueError):
            pass
    if not candidates:
        package = node.get("py:module") or ""
        if target.startswith("dampstab"):
            package, _, _ = target.rpartition(".")
        tail = "." + target.rpartition(".")[2]
        found = sorted(name for name in objects if name.endswith(tail))
        scoped = [name for name in found if name.startswith(package.split("._")[0])]
        candidates = scoped if len(scoped) == 1 else (found if len(found) == 1 else [])
    for name in candidates:
        if name in objects:
            entry = objects[name]
            return make_refnode(
                app.builder, node["refdoc"], entry.docname, entry.node_id, contnode, name
            )
    return None


def setup(app):  # noqa: ANN001, ANN201
    app.connect("missing-reference", _resolve_reexports)
