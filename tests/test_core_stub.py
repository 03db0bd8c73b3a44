"""``roamfree/_core.pyi`` describes the binding as it is: the same functions and classes, the
same methods, the same argument names (checked against the signatures PyO3 gives them), so that
editors and type checkers see the real API."""

import ast
import inspect
from pathlib import Path

from roamfree import _core

STUB = Path(_core.__file__).with_name("_core.pyi")
if not STUB.exists():  # an installed (non-editable) package keeps the stub beside the sources
    STUB = Path(__file__).resolve().parents[1] / "python" / "roamfree" / "_core.pyi"


#: What the stub's entry of a read-only attribute (``@property``) is recorded as.
_PROPERTY = "property"


def _is_property(node: ast.FunctionDef) -> bool:
    return any(isinstance(d, ast.Name) and d.id == "property" for d in node.decorator_list)


def _stub():
    tree = ast.parse(STUB.read_text(encoding="utf-8"))
    functions, classes = {}, {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            functions[node.name] = [a.arg for a in node.args.args]
        elif isinstance(node, ast.ClassDef):
            classes[node.name] = {
                item.name: _PROPERTY if _is_property(item) else [a.arg for a in item.args.args]
                for item in node.body
                if isinstance(item, ast.FunctionDef)
            }
    return functions, classes


def test_the_stub_lists_the_module_s_functions_and_classes():
    functions, classes = _stub()
    public = {n for n in dir(_core) if not n.startswith("_")}
    assert set(functions) | set(classes) == public
    for name, args in functions.items():
        text = getattr(_core, name).__text_signature__
        runtime = [a.strip().split("=")[0] for a in text.strip("()").split(",") if a.strip()]
        assert args == runtime, name


def test_the_stub_lists_each_class_s_methods_with_their_arguments():
    _, classes = _stub()
    for cls_name, methods in classes.items():
        cls = getattr(_core, cls_name)
        if issubclass(cls, BaseException):
            continue
        runtime = {n for n in dir(cls) if not n.startswith("_")}
        stubbed = {n for n in methods if not n.startswith("_")}
        assert stubbed == runtime, (cls_name, sorted(stubbed ^ runtime))
        for name in stubbed:
            # a getter has no signature: the stub must declare it a property, and only it
            getter = inspect.isdatadescriptor(inspect.getattr_static(cls, name))
            assert getter == (methods[name] == _PROPERTY), (cls_name, name, "property" if getter else "method")
            if getter:
                continue
            text = getattr(cls, name).__text_signature__
            runtime_args = [a.strip().split("=")[0] for a in text.strip("()").split(",") if a.strip()]
            runtime_args = ["self" if a == "$self" else ("from_" if a == "from" else a) for a in runtime_args]
            assert methods[name] == runtime_args, (cls_name, name, methods[name], runtime_args)
        if "__init__" in methods:
            text = cls.__text_signature__
            runtime_args = ["self"] + [a.strip().split("=")[0] for a in text.strip("()").split(",") if a.strip()]
            assert methods["__init__"] == runtime_args, cls_name
