"""pyproject.toml builds metadata without setuptools deprecation warnings (SPDX license string)."""

import shutil
import subprocess
import sys


def test_metadata_has_spdx_license_and_no_deprecation_warning(repo_root, tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(repo_root / name, src / name)
    for pkg in ("skelpipe", "skelwam_model"):  # only metadata is built: empty packages suffice
        (src / pkg).mkdir()
        (src / pkg / "__init__.py").write_text("")
    (tmp_path / "meta").mkdir()
    code = ("import sys; from setuptools import build_meta as b; "
            "print(b.prepare_metadata_for_build_wheel(sys.argv[1]))")
    out = subprocess.run([sys.executable, "-W", "always", "-c", code, str(tmp_path / "meta")], cwd=src,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "license" not in out.stderr.lower(), out.stderr  # setuptools warned about the table form
    metadata = (tmp_path / "meta" / out.stdout.strip().splitlines()[-1] / "METADATA").read_text()
    assert "License-Expression: Apache-2.0" in metadata


# ---- dependencies are declared exactly as imported (issue 23) -------------------------------

#: declared, imported by no module: why each is there
NOT_IMPORTED = {"flatbuffers": "mediapipe's import-time need (mediapipe is installed --no-deps)",
                "absl-py": "mediapipe's import-time need", "certifi": "mediapipe's import-time need",
                "pytest-timeout": "a pytest plug-in (the timeout marker)", "ruff": "the linter `make test` runs"}
#: imported (behind importorskip or a plug-in lookup), installed outside pyproject on purpose
OUTSIDE = {"wilor_mini": "the WiLoR estimator plug-in, installed by its user (docs/estimators.md)",
           "lerobot": "make lerobot-check's own venv (its torch pin clashes with ours)"}


def _norm(name: str) -> str:
    import re

    return re.sub(r"[-_.]+", "-", name).lower()


def _requirements(repo_root) -> dict[str, set[str]]:
    """Distribution names of core, each extra and requirements/nodeps.txt (normalised)."""
    import re
    import tomllib

    project = tomllib.loads((repo_root / "pyproject.toml").read_text())["project"]
    name = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
    groups = {"core": project["dependencies"], **project["optional-dependencies"]}
    out = {g: {_norm(name.match(r).group()) for r in reqs} for g, reqs in groups.items()}
    nodeps = [line for line in (repo_root / "requirements" / "nodeps.txt").read_text().splitlines()
              if line.strip() and not line.startswith("#")]
    out["nodeps"] = {_norm(name.match(r).group()) for r in nodeps}
    return out


def _imports(folder) -> set[str]:
    """Top-level names of every import in ``folder``'s Python files, function-local ones and
    ``pytest.importorskip("x")`` included; the standard library and the folder's own modules left out."""
    import ast
    import sys

    local = {p.stem for p in folder.rglob("*.py")} | {p.name for p in folder.rglob("*") if p.is_dir()}
    found = set()
    for path in folder.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and not node.level:
                found.add(node.module.split(".")[0])
            elif isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "importorskip" and node.args \
                    and isinstance(node.args[0], ast.Constant):
                found.add(node.args[0].value.split(".")[0])
    return {m for m in found if m not in sys.stdlib_module_names and m not in local
            and m not in ("skelpipe", "skelwam_model")}


def test_dependencies_are_declared_exactly_as_imported(repo_root):
    """Every third-party import is declared (core or an extra for the packages, the test extra too
    for tests/ and benchmarks/), and every declared package is imported where it is declared for."""
    from importlib.metadata import packages_distributions

    req = _requirements(repo_root)
    providers = {m: {_norm(d) for d in ds} for m, ds in packages_distributions().items()}
    runtime = req["core"] | req["cluster"] | req["wan"] | req["nodeps"]
    scopes = {"skelpipe": runtime, "skelwam_model": runtime, "benchmarks": req["core"] | req["test"],
              "tests": runtime | req["test"]}
    imported = {folder: _imports(repo_root / folder) for folder in scopes}
    undeclared = sorted(f"{folder}: {m} (from {', '.join(sorted(providers.get(m, ()))) or 'nothing installed'})"
                        for folder, allowed in scopes.items() for m in imported[folder]
                        if m not in OUTSIDE and not providers.get(m, set()) & allowed)
    assert not undeclared, "imported but not declared in pyproject.toml:\n" + "\n".join(undeclared)

    def dists(*folders):
        return set().union(*({d for m in imported[f] for d in providers.get(m, ())} for f in folders))

    unused = sorted(f"{group}: {d}" for group, folders in (("core", ("skelpipe", "skelwam_model")),
                                                          ("cluster", ("skelpipe",)), ("wan", ("skelwam_model",)),
                                                          ("test", ("tests", "benchmarks", "skelwam_model")))
                    for d in req[group] - dists(*folders) if d not in NOT_IMPORTED)
    assert not unused, "declared in pyproject.toml but never imported there:\n" + "\n".join(unused)
