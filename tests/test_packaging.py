"""The distribution: ``baselines`` and ``train`` are packages of it, with the files they read at
run time, and the README's "Use the baseline in your own code" snippet runs outside the
repository, with no ``PYTHONPATH``."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import urllib.parse
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: What the wheel is built from.
SOURCES = ("pyproject.toml", "README.md", "robotino_gym", "baselines", "train")


def _readme_snippet() -> str:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme.split("### Use the baseline in your own code\n", 1)[1].split("\n#", 1)[0]
    (code,) = re.findall(r"```python\n(.*?)```", section, flags=re.DOTALL)
    return code


def _packages_in_pyproject() -> set[str] | None:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        return None
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    include = config["tool"]["setuptools"]["packages"]["find"]["include"]
    return {re.split(r"[.*]", pattern)[0] for pattern in include}


def _clean_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MPLBACKEND"] = "Agg"
    return env


#: Prints what the interpreter, run outside the checkout, has installed as robotino_gym.
_INSTALLED = """
import importlib.metadata as m, json
try:
    d = m.distribution("robotino_gym")
except m.PackageNotFoundError:
    print("null")
else:
    print(json.dumps([d.read_text("direct_url.json"), d.read_text("top_level.txt")]))
"""


def _stale_install(tmp_path: Path) -> str | None:
    """Why the installed distribution cannot stand for this checkout, or ``None``.

    An editable install of another checkout, or one made from an older ``pyproject.toml``
    (its top-level packages differ from this one's), is the developer's environment, not the
    project: the test says to reinstall instead of failing. A regular install, or none at all,
    is what a user has, and the test runs. The distribution is looked up the way the snippet
    will see it: by this interpreter, outside the checkout (whose own ``*.egg-info`` would
    answer first on ``sys.path`` here).
    """
    run = subprocess.run(
        [sys.executable, "-c", _INSTALLED],
        cwd=tmp_path,
        env=_clean_env(),
        capture_output=True,
        text=True,
        check=True,
    )
    found = json.loads(run.stdout)
    if found is None:
        return None
    direct = json.loads(found[0] or "{}")
    if not direct.get("dir_info", {}).get("editable"):
        return None
    source = Path(urllib.parse.unquote(urllib.parse.urlparse(direct["url"]).path))
    if source.resolve() != ROOT:
        return f"robotino_gym is installed in editable mode from {source}, not from {ROOT}"
    wanted = _packages_in_pyproject()
    installed = set((found[1] or "").split())
    if wanted is not None and installed != wanted:
        return (
            f"the editable install predates pyproject.toml (packages {sorted(installed)}, "
            f"now {sorted(wanted)}); run pip install -e . again"
        )
    return None


def _outside(tmp_path: Path, code: str, timeout: float) -> subprocess.CompletedProcess:
    """Run ``code`` as a script in ``tmp_path`` with this interpreter and no PYTHONPATH."""
    reason = _stale_install(tmp_path)
    if reason:
        pytest.skip(reason)
    script = tmp_path / "snippet.py"
    script.write_text(code, encoding="utf-8")
    return subprocess.run(
        [sys.executable, str(script)],
        cwd=tmp_path,
        env=_clean_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_baselines_and_train_import_outside_the_repository(tmp_path):
    code = (
        "import sys\n"
        f"assert not any(p and p.rstrip('/') == {str(ROOT)!r} for p in sys.path), sys.path\n"
        "import baselines.policy, train.train\n"
        "from baselines.policy import CascadePolicy\n"
        "print(baselines.__file__)\n"
        "print(train.__file__)\n"
    )
    run = _outside(tmp_path, code, timeout=120)
    assert run.returncode == 0, run.stderr
    where = [Path(line) for line in run.stdout.split()]
    assert [p.parent.name for p in where] == ["baselines", "train"]


def test_the_wheel_holds_the_scripts_and_the_files_they_read(tmp_path):
    pytest.importorskip("setuptools", minversion="68")
    src = tmp_path / "src"
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
            shutil.copytree(path, src / name, ignore=ignore)
        else:
            src.mkdir(exist_ok=True)
            shutil.copy2(path, src / name)
    out = tmp_path / "wheel"
    build = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q"]
    subprocess.run([*build, "-w", str(out), str(src)], check=True, capture_output=True)
    (wheel,) = out.glob("robotino_gym-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"robotino_gym", "baselines", "train"}
    expected = [
        *(ROOT / "baselines").glob("*.py"),
        *(ROOT / "train").glob("*.py"),
        *(ROOT / "train" / "configs").glob("*.yml"),
        *(p for p in (ROOT / "train" / "pretrained").rglob("*") if p.is_file()),
        *(ROOT / "robotino_gym" / "field" / "data").glob("*.json"),
        ROOT / "robotino_gym" / "py.typed",
    ]
    missing = sorted({p.relative_to(ROOT).as_posix() for p in expected} - names)
    assert not missing, missing
    assert {"train/configs/ppo.yml", "train/pretrained/README.md"} <= names


@pytest.mark.slow
def test_the_readme_snippet_runs_outside_the_repository(tmp_path):
    """Exactly the README's code: the baseline drives lane_change and RecordVideo writes it;
    the video lasts as long as the episode (one frame per step at 50 fps)."""
    pytest.importorskip("moviepy")
    run = _outside(tmp_path, _readme_snippet(), timeout=900)
    assert run.returncode == 0, run.stderr
    assert "Warning" not in run.stderr, run.stderr
    assert run.stdout.strip() == (
        "success 1, max path deviation 0.76 mm, transport time 11.68 s"
    ), run.stdout
    (video,) = (tmp_path / "videos").glob("*.mp4")
    assert video.name == "baseline-episode-0.mp4"
    from moviepy import VideoFileClip

    with VideoFileClip(str(video)) as clip:
        assert clip.fps == pytest.approx(50.0, rel=1e-3)
        # the reset's frame and one per step until the episode ends, at arrival (11.68 s):
        # the video plays in real time (at 25 fps, the earlier rate, it lasted 23.4 s)
        assert clip.duration == pytest.approx(11.68 + 0.02, abs=0.041)


def test_the_readme_quick_start_is_two_commands_with_cpu_torch():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = readme.split("## Quick start", 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
    commands = [line for line in block.splitlines() if line and not line.startswith("#")]
    assert len(commands) == 2
    torch = next(part for part in commands[1].split(" && ") if '"torch==' in part)
    assert re.fullmatch(
        r'pip install "torch==[\d.]+" --(extra-)?index-url https://download\.pytorch\.org/whl/cpu',
        torch,
    ), torch
    # the same pin as CI's
    pin = re.search(r"torch==[\d.]+", torch).group(0)
    assert pin in (ROOT / ".ci" / "run").read_text(encoding="utf-8")
