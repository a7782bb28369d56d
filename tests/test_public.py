"""The public face: `import reach` is light, and each public name is the stage's own function,
loaded the first time it is used (torch only with the model functions)."""

from __future__ import annotations

import inspect
import subprocess
import sys

import pytest

import reach

NAMES = ("open_session", "propose_labels", "build_dataset", "train", "load_model", "evaluate",
         "denoise_takes", "run_demo")


def _modules_after(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", f"import sys, reach\n{code}\n"
                          "print(' '.join(m for m in ('torch', 'pandas', 'cv2') if m in sys.modules))"],
                         capture_output=True, text=True, check=True).stdout
    return set(out.split())


def test_import_reach_loads_nothing_heavy():
    assert _modules_after("") == set()


def test_the_data_functions_need_no_torch_until_a_model_function_is_called():
    looked_up = "reach.open_session; reach.build_dataset; reach.propose_labels; reach.load_model; reach.train"
    assert "torch" not in _modules_after(looked_up)
    assert "torch" in _modules_after("try:\n    reach.load_model('/nowhere/model.pt')\nexcept Exception:\n    pass")


def test_every_public_name_is_its_stages_function():
    from reach.capture.session import open_session
    from reach.dataset.build import build_dataset
    from reach.model.generate import load_model

    assert sorted(NAMES) == sorted(n for n in reach.__all__ if n != "__version__")
    assert (reach.open_session, reach.build_dataset) == (open_session, build_dataset)
    assert reach.load_model.__wrapped__ is load_model
    assert inspect.signature(reach.load_model) == inspect.signature(load_model)
    assert all(callable(getattr(reach, name)) for name in NAMES)
    with pytest.raises(AttributeError, match="no attribute 'compare'"):
        reach.compare  # noqa: B018  (not built yet: the look-up must fail, not return None)


def test_open_session_reads_a_session_and_refuses_a_folder_that_is_none(tmp_path):
    from cli_helpers import FIXTURES

    from reach.core.errors import SessionError

    session = reach.open_session(FIXTURES / "sim" / "lab1")
    assert len(session.take_paths()) == 7
    with pytest.raises(SessionError, match="not a reach session"):
        reach.open_session(tmp_path)


def test_the_model_functions_work_through_the_face(tiny_run):
    from reach.model.generate import load_model

    model = reach.load_model(tiny_run / "model.pt")
    direct = load_model(tiny_run / "model.pt")
    pick, place = [0.3, -0.5, -0.4], [-0.3, -0.4, -0.5]
    assert (model.sample(pick, place, n=2, seed=3) == direct.sample(pick, place, n=2, seed=3)).all()
