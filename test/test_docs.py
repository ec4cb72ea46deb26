"""The product's text: the README's size and links, the generated parameter reference,
no history of the work in the repository, and package.xml's dependencies."""

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

from throw_cell import parameter_docs
from throw_cell.params import PARAMETERS

ROOT = Path(__file__).resolve().parents[1]
PRODUCT = ("throw_planner", "throw_sim", "throw_cell")
# The work's history, which belongs in git log: "session 23's figures", "beside 568f480".
HISTORY = re.compile(
    r"(?<![_\w\"])sessions?\b(?!\")"  # not start_new_session, pytest's scope="session"
    r"|\b(?:beside|before|since|after|at|until) (?:commit )?[0-9a-f]{7,40}\b"
    r"|\b(?:last|previous|earlier) (?:time|run|version)\b", re.IGNORECASE)
TEXT_SUFFIXES = {".py", ".md", ".yaml", ".xml", ".txt", ".cfg", ".ini", ".toml", ".sh", ""}


def tracked_text_files() -> list[Path]:
    listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"],
                            cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return [ROOT / name for name in listed.split()
            if Path(name).suffix in TEXT_SUFFIXES and (ROOT / name).is_file()]


def test_the_readme_is_short_and_its_links_resolve():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 250
    links = re.findall(r"\]\(([^)#\s]+)", readme)
    assert any(link.startswith("docs/") for link in links)
    missing = [link for link in links if "://" not in link and not (ROOT / link).exists()]
    assert not missing, f"README links to missing files: {missing}"


def test_every_doc_the_readme_names_links_back_to_existing_files():
    for doc in sorted((ROOT / "docs").glob("*.md")):
        for link in re.findall(r"\]\(([^)#\s]+)", doc.read_text()):
            if "://" not in link:
                assert (doc.parent / link).exists(), f"{doc.name} links to missing {link}"


def test_the_parameter_reference_is_current_and_complete():
    assert all(spec.description.strip() for spec in PARAMETERS)
    for node, specs in parameter_docs.node_parameters().items():
        assert all(spec.description.strip() for spec in specs), node
    written = (ROOT / "docs" / "parameters.md").read_text()
    assert written == parameter_docs.render(), (
        "docs/parameters.md is stale: python -m throw_cell.parameter_docs > docs/parameters.md")
    assert all(f"`{spec.name}`" in written for spec in PARAMETERS)


def test_the_repository_speaks_of_the_product_not_of_its_history():
    found = []
    for path in tracked_text_files():
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if path.name != "test_docs.py" and HISTORY.search(line):
                found.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()[:100]}")
    assert not found, "history words:\n" + "\n".join(found[:40])


@pytest.mark.parametrize("line", ["session 23's benchmarks", "as in the last session",
                                  "measured beside 568f480", "Sessions 4-6"])
def test_the_history_pattern_finds_history(line):
    assert HISTORY.search(line)


@pytest.mark.parametrize("line", ['@pytest.fixture(scope="session")',
                                  "Popen(..., start_new_session=True)"])
def test_the_history_pattern_leaves_code_alone(line):
    assert not HISTORY.search(line)


def third_party_imports() -> set[str]:
    """The top-level modules the product imports, beyond the standard library and itself."""
    modules = set()
    for package in PRODUCT:
        for source in (ROOT / package).rglob("*.py"):
            for node in ast.walk(ast.parse(source.read_text())):
                if isinstance(node, ast.Import):
                    modules |= {alias.name.split(".")[0] for alias in node.names}
                elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                    modules.add(node.module.split(".")[0])
    return {m for m in modules - set(PRODUCT) if m not in sys.stdlib_module_names}


# a module's package.xml key: a rosdep key, or a name its pip-only comment gives
PACKAGE_KEYS = {"numpy": "python3-numpy", "numba": "python3-numba", "scipy": "python3-scipy",
                "yaml": "python3-yaml", "matplotlib": "python3-matplotlib",
                "pinocchio": "pinocchio", "example_robot_data": "example-robot-data",
                "rosbags": "rosbags", "mcap": "mcap", "launch": "launch",
                "launch_ros": "launch_ros"}


def test_package_xml_declares_every_runtime_dependency():
    manifest = (ROOT / "package.xml").read_text()
    declared = set(re.findall(r"<(?:exec_)?depend>([^<]+)</", manifest))
    pip_only = " ".join(re.findall(r"<!--(.*?)-->", manifest, re.DOTALL))
    missing = []
    for module in sorted(third_party_imports()):
        key = PACKAGE_KEYS.get(module, module)
        if key not in declared and not re.search(rf"\b{re.escape(key)}\b", pip_only):
            missing.append(f"{module} ({key})")
    assert not missing, f"package.xml declares no dependency for {missing}"
