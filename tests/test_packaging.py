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
