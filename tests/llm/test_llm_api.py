"""The public faces of logscan.llm and logscan.describe: registries and ``__all__``."""

from __future__ import annotations

import logscan.describe as describe
import logscan.llm as llm


def test_all_lists_exactly_the_public_names() -> None:
    for mod in (llm, describe):
        for name in mod.__all__:
            assert hasattr(mod, name), f"{mod.__name__}.{name}"
        # every class or function of the package that the package namespace holds is exported
        own = {
            n
            for n, v in vars(mod).items()
            if not n.startswith("_")
            and callable(v)
            and getattr(v, "__module__", "").startswith(mod.__name__)
        }
        assert own <= set(mod.__all__), own - set(mod.__all__)


def test_registries_name_every_implementation() -> None:
    assert set(llm.BACKENDS) == {"openai", "local", "llamacpp"}
    assert set(describe.DESCRIBERS) == {"annotations", "owlvit", "relations", "vlm"}
    for name, cls in llm.BACKENDS.items():
        assert cls.name == name
    for name, cls in describe.DESCRIBERS.items():
        assert cls.name == name
