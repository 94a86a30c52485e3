"""The docs are tested: they build offline with warnings as errors, a broken reference or a missing
page fails the build, the guide's Python snippets run, and every CLI command and flag, config field
and public API name is on the reference pages."""

import argparse
import os
import re
import runpy
import shutil
import subprocess
import sys
import typing
from importlib.metadata import version
from pathlib import Path

import pytest
from pydantic import BaseModel

import biorob_ocp
from biorob_ocp.cli import build_parser
from biorob_ocp.common.config import RobotConfig, ScenarioConfig, TaskConfig

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted(p for p in DOCS.rglob("*.md") if "_build" not in p.parts)
pytestmark = pytest.mark.xdist_group("docs")


def sphinx(source: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sphinx", "-E", "-b", "html", "-W", "--keep-going", "-n", "-q", str(source), str(out)],
        capture_output=True,
        text=True,
        env={**os.environ, "NO_COLOR": "1"},
    )


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    """The docs built as ``make docs`` builds them; any warning fails."""
    out = tmp_path_factory.mktemp("docs") / "html"
    result = sphinx(DOCS, out)
    assert result.returncode == 0 and "WARNING" not in result.stderr, result.stderr
    return out


def text_of(page: Path) -> str:
    return re.sub(r"\s+", " ", page.read_text())


def test_the_docs_build_offline_with_every_page(built):
    pages = {p.relative_to(built).with_suffix("").as_posix() for p in built.rglob("*.html")}
    expected = {p.relative_to(DOCS).with_suffix("").as_posix() for p in PAGES}
    assert expected <= pages, expected - pages
    for page in built.rglob("*.html"):  # nothing is fetched from the network when a page opens (links aside)
        html = page.read_text()
        assert not re.search(r"""<(script|img|iframe)[^>]*\ssrc=["']https?://""", html), page
        assert not re.search(r"""<link[^>]*\shref=["']https?://""", html), page


def test_a_broken_reference_or_a_missing_page_fails_the_build(tmp_path):
    copy = tmp_path / "docs"
    shutil.copytree(DOCS, copy, ignore=shutil.ignore_patterns("_build"))
    for name in ("CHANGELOG.md", "bench/results.md"):
        (tmp_path / name).parent.mkdir(exist_ok=True)
        shutil.copy(ROOT / name, tmp_path / name)
    (copy / "guide" / "viewing.md").unlink()  # a page the toctree lists
    with (copy / "guide" / "tasks.md").open("a") as page:  # a reference to no page
        page.write("\nSee {doc}`robots-of-mars`.\n")
    result = sphinx(copy, tmp_path / "html")
    assert result.returncode != 0
    assert "nonexisting document 'guide/viewing'" in result.stderr, result.stderr
    assert "robots-of-mars" in result.stderr, result.stderr


def snippets(page: Path) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", page.read_text(), flags=re.S | re.M)


@pytest.mark.parametrize(
    "page", [p for p in [*PAGES, ROOT / "README.md"] if snippets(p)], ids=lambda p: p.relative_to(ROOT).as_posix()
)
def test_the_snippets_of_a_page_run(page, monkeypatch, tmp_path):
    """Each page's Python blocks, in order, in one namespace, from the repository root (their
    assertions are part of them)."""
    monkeypatch.chdir(ROOT)
    script = tmp_path / "snippets.py"
    script.write_text("\n\n".join(snippets(page)))
    runpy.run_path(str(script), run_name="__snippets__")


def parser_options(parser: argparse.ArgumentParser, prefix: str = "") -> list[str]:
    """``command --flag`` for every command and flag of the parser."""
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out.append(f"{prefix}{name}")
                out += parser_options(sub, f"{prefix}{name} ")
        else:
            out += [f"{prefix}{flag}" for flag in action.option_strings]
    return out


def test_every_command_and_flag_is_in_the_cli_reference(built):
    page = text_of(built / "reference" / "cli.html")
    options = parser_options(build_parser())
    assert len(options) > 40
    for option in options:
        *command, flag = option.split(" ")
        section = page if not command else page[page.index(f'id="{command[0]}"') :]
        assert flag in section, option


def config_fields(model: type[BaseModel], prefix: str = "") -> list[str]:
    """Every field of a schema, dotted, walked here apart from the docs' generator."""
    out = []
    for name, field in model.model_fields.items():
        key = f"{prefix}.{name}" if prefix else name
        out.append(key)
        stack = [field.annotation]
        while stack:
            kind = stack.pop()
            if isinstance(kind, type) and issubclass(kind, BaseModel):
                list_of = typing.get_origin(field.annotation) is list
                out += config_fields(kind, key + ("[]" if list_of else ""))
            else:
                stack += typing.get_args(kind)
    return out


@pytest.mark.parametrize("schema, prefix", [(TaskConfig, ""), (RobotConfig, ""), (ScenarioConfig, "")])
def test_every_config_field_is_in_the_config_reference(built, schema, prefix):
    page = text_of(built / "reference" / "config.html")
    fields = config_fields(schema, prefix)
    assert len(fields) >= 9
    missing = [f for f in fields if f'<span class="pre">{f}</span>' not in page]
    assert not missing, missing


def test_every_public_name_is_in_the_api_reference(built):
    page = (built / "reference" / "api.html").read_text()
    missing = [name for name in biorob_ocp.__all__ if f'id="biorob_ocp.{name}"' not in page]
    assert not missing, missing


def test_one_version_in_one_place():
    """The changelog's newest release is the package's version, which the CLI prints."""
    changelog = (ROOT / "CHANGELOG.md").read_text()
    releases = re.findall(r"^## \[([^\]]+)\]", changelog, flags=re.M)
    assert releases[0] == "Unreleased" and releases[1] == version("biorob-ocp") == biorob_ocp.__version__
    result = subprocess.run([sys.executable, "-m", "biorob_ocp.cli", "--version"], capture_output=True, text=True)
    assert result.returncode == 0 and result.stdout.strip() == f"biorob-ocp {version('biorob-ocp')}"


def test_the_readme_stays_short_and_every_link_resolves():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", readme):
        if not target.startswith("http"):
            assert (ROOT / target).exists(), target
