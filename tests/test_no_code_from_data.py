"""No code from data: a bag, a mapping or a stored result from another lab is untrusted input.

1. The package source is walked (``ast``) for everything that can run code
   or build objects from bytes: pickle/marshal/shelve/dill/joblib, ``eval``,
   ``exec``, ``compile``, unsafe YAML loading, ``numpy.load(allow_pickle=True)``,
   ``pandas.read_pickle``, ``os.system``/``os.popen``, ``subprocess`` with
   ``shell=True`` and imports by computed name. The few reviewed uses are
   listed in ``ALLOWED`` with the reason; the checker itself is tested on
   planted snippets so it cannot silently pass.
2. Output paths derived from a recording (topic names, frame ids, stored
   role names) cannot leave the output directory.
"""

from __future__ import annotations

import ast
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import fieldkit
from fieldkit.errors import FieldkitError

PACKAGE = Path(fieldkit.__file__).resolve().parent

FORBIDDEN_MODULES = {"pickle", "cPickle", "_pickle", "marshal", "shelve", "dill", "cloudpickle", "joblib",
                     "jsonpickle"}
FORBIDDEN_BUILTINS = {"eval", "exec", "compile", "__import__"}
UNSAFE_YAML = {"unsafe_load", "unsafe_load_all", "full_load", "full_load_all"}

#: (file name, enclosing function, what) -> why it is safe.
ALLOWED = {
    ("codegen.py", "to_python", "exec"): "compiles Python translated from fieldkit's own casadi model graph "
                                         "(operation table + float constants); recordings never reach it",
    ("codegen.py", "to_python", "compile"): "same as exec above",
    ("__init__.py", "_forget_interrupt", "exec"): "exec of the empty constant string (fieldkit.cli): it clears "
                                                  "CPython's 'unhandled KeyboardInterrupt' flag; no data reaches it",
    ("lazy.py", "__getattr__", "import_module"): "the one lazy-export helper: a name looked up in the package's "
                                                 "fixed {name: module} table (code constants, never data)",
}


def _qualname(node: ast.AST) -> str:
    """'a.b.c' of a Name/Attribute chain ('' otherwise)."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        parts.append(node.id)
        return ".".join(reversed(parts))
    return ""


class _Checker(ast.NodeVisitor):
    def __init__(self, filename: str) -> None:
        self.filename, self.func, self.problems = filename, "<module>", []
        self.assigned: dict[str, str] = {}  # simple name -> source of its last assignment (for Loader=loader)

    def _flag(self, node: ast.AST, what: str, detail: str) -> None:
        if (self.filename, self.func, what) not in ALLOWED:
            self.problems.append(f"{self.filename}:{node.lineno} in {self.func}: {detail}")

    def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
        outer, self.func = self.func, node.name
        self.generic_visit(node)
        self.func = outer

    visit_AsyncFunctionDef = visit_FunctionDef  # type: ignore[assignment]

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            if alias.name.split(".")[0] in FORBIDDEN_MODULES:
                self._flag(node, alias.name, f"imports {alias.name}")

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        mod = (node.module or "").split(".")[0]
        if mod in FORBIDDEN_MODULES:
            self._flag(node, mod, f"imports from {node.module}")
        if mod == "yaml" and any(a.name in UNSAFE_YAML | {"load", "load_all", "Loader", "UnsafeLoader",
                                                          "FullLoader"} for a in node.names):
            self._flag(node, "yaml", f"imports {', '.join(a.name for a in node.names)} from yaml")

    def visit_Assign(self, node: ast.Assign) -> None:
        for target in node.targets:
            if isinstance(target, ast.Name):
                self.assigned[target.id] = ast.unparse(node.value)
        self.generic_visit(node)

    def visit_Call(self, node: ast.Call) -> None:
        name = _qualname(node.func)
        last = name.rsplit(".", 1)[-1]
        kw = {k.arg: k.value for k in node.keywords if k.arg}
        if name in FORBIDDEN_BUILTINS:
            self._flag(node, name, f"calls {name}()")
        elif name.startswith("yaml.") and last in UNSAFE_YAML:
            self._flag(node, "yaml", f"calls {name}()")
        elif name.startswith("yaml.") and last in ("load", "load_all"):
            loader = kw.get("Loader", node.args[1] if len(node.args) > 1 else None)
            text = "" if loader is None else ast.unparse(loader)
            text = self.assigned.get(text, text)
            if "SafeLoader" not in text or any(bad in text for bad in ("Unsafe", "FullLoader", "yaml.Loader")):
                self._flag(node, "yaml", f"calls {name}() without a safe loader ({text or 'none'})")
        elif last == "YAML" and isinstance(kw.get("typ"), ast.Constant) and kw["typ"].value == "unsafe":
            self._flag(node, "yaml", "ruamel YAML(typ='unsafe')")
        elif last == "read_pickle":
            self._flag(node, "read_pickle", f"calls {name}()")
        elif last == "load" and name.split(".")[0] in ("np", "numpy"):
            flag = kw.get("allow_pickle")
            if not (isinstance(flag, ast.Constant) and flag.value is False) and flag is not None:
                self._flag(node, "np.load", "numpy.load with allow_pickle")
        elif name in ("os.system", "os.popen", "os.execv", "os.execvp", "os.spawnl", "commands.getoutput"):
            self._flag(node, name, f"calls {name}()")
        elif name.startswith("subprocess.") or last in ("Popen", "check_output", "check_call", "getoutput",
                                                         "getstatusoutput"):
            shell = kw.get("shell")
            if last in ("getoutput", "getstatusoutput") or (
                    shell is not None and not (isinstance(shell, ast.Constant) and shell.value is False)):
                self._flag(node, "subprocess", f"runs a shell: {ast.unparse(node)[:80]}")
            if node.args and isinstance(node.args[0], (ast.Constant, ast.JoinedStr, ast.BinOp)):
                self._flag(node, "subprocess", f"command given as one string: {ast.unparse(node)[:80]}")
        elif last == "import_module" and not all(isinstance(a, ast.Constant) for a in node.args):
            self._flag(node, "import_module", f"imports a module by computed name: {ast.unparse(node)[:80]}")
        self.generic_visit(node)


def _check_source(source: str, filename: str) -> list[str]:
    checker = _Checker(filename)
    checker.visit(ast.parse(source))
    return checker.problems


def test_package_has_no_code_from_data():
    files = sorted(PACKAGE.rglob("*.py"))
    assert len(files) > 50  # the walk really covers the package
    problems = [p for f in files for p in _check_source(f.read_text(encoding="utf-8"), f.name)]
    assert not problems, "unsafe deserialisation / code execution:\n" + "\n".join(problems)


@pytest.mark.parametrize("snippet", [
    "import pickle\n",
    "from marshal import loads\n",
    "import shelve\n",
    "import joblib\n",
    "x = eval(text)\n",
    "exec(code)\n",
    "f = compile(src, 'x', 'exec')\n",
    "import yaml\nyaml.load(text)\n",
    "import yaml\nyaml.load(text, Loader=yaml.Loader)\n",
    "import yaml\nyaml.load(text, Loader=yaml.FullLoader)\n",
    "import yaml\nyaml.full_load(text)\n",
    "import yaml\nyaml.unsafe_load(text)\n",
    "from yaml import load\n",
    "import pandas as pd\npd.read_pickle(path)\n",
    "import numpy as np\nnp.load(path, allow_pickle=True)\n",
    "import os\nos.system('ls ' + name)\n",
    "import subprocess\nsubprocess.run(cmd, shell=True)\n",
    "import subprocess\nsubprocess.check_output(f'gcc {name}', shell=flag)\n",
    "import subprocess\nsubprocess.run('gcc x.c')\n",
    "import importlib\nimportlib.import_module(name)\n",
    "__import__(name)\n",
])
def test_checker_flags_planted_snippets(snippet):
    assert _check_source(snippet, "planted.py"), snippet


@pytest.mark.parametrize("snippet", [
    "import yaml\nyaml.load(text, Loader=yaml.SafeLoader)\n",
    "import yaml\nloader = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)\nyaml.load(text, Loader=loader)\n",
    "import yaml\nyaml.safe_load(text)\n",
    "import subprocess\nsubprocess.run([cc, '-o', out, src], capture_output=True)\n",
    "import numpy as np\nnp.load(path)\n",
    "import importlib\nimportlib.import_module('fieldkit.io')\n",
    "import json\njson.loads(text)\n",
])
def test_checker_passes_safe_snippets(snippet):
    assert not _check_source(snippet, "safe.py"), snippet


# -- output paths derived from recording strings stay inside the output directory -------------------------

HOSTILE_TOPICS = ["/../../../../escape_odom", "..", "/tmp/fieldkit_escape/abs", "/a\\..\\..\\b", "/nul\x00byte",
                  "/new\nline"]


def _files(root: Path) -> set[Path]:
    return {p for p in root.rglob("*")}


def test_import_of_a_bag_with_hostile_topic_names_writes_only_inside_out(tmp_path, capsys):
    from bags import odom_stream, write_mcap

    from fieldkit.cli import main
    from fieldkit.io.readers.typestores import default_store

    store = default_store("cdr")
    streams = [odom_stream(store, topic=HOSTILE_TOPICS[0], n=30, frames=("../../frame", "/etc/passwd"))]
    streams += [odom_stream(store, topic=t, n=3, t0=10**18 + 1000 * i) for i, t in enumerate(HOSTILE_TOPICS[1:])]
    sandbox = tmp_path / "sandbox"
    sandbox.mkdir()
    bag = write_mcap(sandbox / "hostile.mcap", streams)
    before = _files(tmp_path)
    out = sandbox / "deep" / "out"
    out.parent.mkdir()
    code = main(["import", str(bag), "--out", str(out), "--odom", HOSTILE_TOPICS[0], "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    created = _files(tmp_path) - before - {out.parent}
    outside = sorted(str(p) for p in created if out not in p.parents and p != out)
    assert not outside, f"files written outside {out}: {outside}"
    names = {p.name for p in out.iterdir()}
    assert "aligned.parquet" in names and not any(".." in n or "escape" in n for n in names)
    assert not Path("/tmp/fieldkit_escape").exists()
    audit = json.loads((out / "audit.json").read_text(encoding="utf-8"))
    assert audit["mapping"]["odom"]["topic"] == HOSTILE_TOPICS[0]  # the name is kept as data, not as a path


def _recording_with_role(role: str):
    from fieldkit.recording.recording import Recording

    t = np.arange(3) * 0.1
    state = pd.DataFrame({c: t for c in ("x", "y", "psi", "u", "v", "r")}, index=t)
    return Recording({"state": state, role: pd.DataFrame({"a": t}, index=t)})


@pytest.mark.parametrize("role", ["../escape", "../../escape", "/tmp/fieldkit_escape_abs", "sub/dir", ".hidden",
                                  "", "a\x00b", "..\\escape"])
def test_stored_recording_role_names_cannot_escape(tmp_path, role):
    from fieldkit.recording.store import save_recording

    sandbox = tmp_path / "sandbox"
    sandbox.mkdir()
    before = _files(tmp_path)
    with pytest.raises(FieldkitError, match="table name"):
        save_recording(_recording_with_role(role), sandbox / "run")
    assert _files(tmp_path) == before  # nothing written, in or out of the sandbox
    assert not Path("/tmp/fieldkit_escape_abs.parquet").exists()


def test_loading_a_stored_recording_with_hostile_role_names_is_refused(tmp_path):
    from fieldkit.recording.store import load_recording, save_recording

    run = save_recording(_recording_with_role("extra"), tmp_path / "run")
    secret = tmp_path / "secret.parquet"
    pd.DataFrame({"a": [1.0]}).to_parquet(secret)
    meta = json.loads((run / "meta.json").read_text(encoding="utf-8"))
    meta["roles"] = ["state", "../secret"]
    (run / "meta.json").write_text(json.dumps(meta), encoding="utf-8")
    with pytest.raises(FieldkitError, match="table name"):
        load_recording(run)
