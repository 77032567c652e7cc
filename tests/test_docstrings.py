"""Every public function and class of the math packages documents its parameters (numpydoc).

In the style of python-control's docstring test: for each public callable defined in a module
of the listed packages, the docstring exists and every parameter of its signature appears in
it as a numpydoc entry (``name : type`` or ``a, b : type``; ``*args``/``**kwargs`` as ``**name``).
Classes are checked on their ``__init__`` parameters and their public methods; a dataclass
field may instead carry its meaning in ``param(doc=...)``.
"""

import dataclasses
import importlib
import inspect
import pkgutil
import re

import pytest

PACKAGES = ["daemon.assist", "robot_sim", "device_sim"]


def modules():
    for pkg_name in PACKAGES:
        pkg = importlib.import_module(pkg_name)
        yield pkg
        for info in pkgutil.iter_modules(pkg.__path__, pkg_name + "."):
            yield importlib.import_module(info.name)


def public_objects():
    for mod in modules():
        for name, obj in vars(mod).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
                continue
            if inspect.isfunction(obj) or inspect.isclass(obj):
                yield f"{mod.__name__}.{name}", obj


def documented_names(doc: str) -> set[str]:
    names = set()
    for line in doc.splitlines():
        m = re.match(r"^\s*(\*{0,2}[A-Za-z_]\w*(?:\s*,\s*\*{0,2}[A-Za-z_]\w*)*)\s*(?::|$)", line)
        if m:
            names.update(n.strip() for n in m.group(1).split(","))
    return names


def undocumented(func, doc: str, skip=()) -> list[str]:
    try:
        sig = inspect.signature(func)
    except (TypeError, ValueError):
        return []
    have = documented_names(doc)
    missing = []
    for p in sig.parameters.values():
        if p.name in ("self", "cls") or p.name in skip:
            continue
        shown = {inspect.Parameter.VAR_POSITIONAL: "*", inspect.Parameter.VAR_KEYWORD: "**"}.get(p.kind, "") + p.name
        if shown not in have and p.name not in have:
            missing.append(shown)
    return missing


def field_docs(cls) -> set[str]:
    if not dataclasses.is_dataclass(cls):
        return set()
    return {f.name for f in dataclasses.fields(cls) if f.metadata.get("doc")}


def problems(name, obj) -> list[str]:
    doc = inspect.getdoc(obj) or ""
    if not doc.strip():
        return [f"{name}: no docstring"]
    if inspect.isfunction(obj):
        return [f"{name}: parameter {p} undocumented" for p in undocumented(obj, doc)]
    out = []
    if ("__init__" in vars(obj) or dataclasses.is_dataclass(obj)) and not getattr(obj, "_is_protocol", False):
        out += [f"{name}: parameter {p} undocumented" for p in undocumented(obj.__init__, doc, field_docs(obj))]
    for mname, meth in vars(obj).items():
        if mname.startswith("_") or not inspect.isfunction(meth):
            continue
        mdoc = inspect.getdoc(meth) or ""
        if not mdoc.strip():
            out.append(f"{name}.{mname}: no docstring")
        else:
            out += [f"{name}.{mname}: parameter {p} undocumented" for p in undocumented(meth, mdoc)]
    return out


OBJECTS = dict(public_objects())


def test_the_packages_have_public_objects_to_check():
    assert {
        "daemon.assist.proposed.ProposedAssist",
        "daemon.assist.conventional.ConventionalAssist",
        "daemon.assist.conventional.NoAssist",
        "daemon.assist.lpf.FirstOrderLowPass",
    } <= set(OBJECTS)


@pytest.mark.parametrize("name", sorted(OBJECTS))
def test_public_parameters_are_documented(name):
    assert problems(name, OBJECTS[name]) == []


def test_the_checker_catches_an_undocumented_parameter():
    def f(points, v, *, dt=0.1, **extra):
        """Do it.

        Parameters
        ----------
        points, v : float
            Documented together.
        dt : float
        """

    assert undocumented(f, inspect.getdoc(f)) == ["**extra"]
    assert problems("f", f) == ["f: parameter **extra undocumented"]
