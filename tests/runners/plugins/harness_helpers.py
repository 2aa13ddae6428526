"""Helpers shared by the harness tests (importable because conftest puts this folder on sys.path)."""

from pathlib import Path

PLUGINS = Path(__file__).parent
TOY_SUITE = PLUGINS / "toy.toml"


def toy_suite(tmp_path: Path, methods: list[str], *, timeout_s: float = 4, reps: int = 1,
              shapes: str = '"test"', extra: str = "", name: str = "toyrun") -> Path:
    """Write a suite over the toy dataset with the given method entries (TOML inline tables)."""
    entries = "\n".join(f"[[experiments.toy.methods]]\n{m}\n" for m in methods)
    text = (f'name = "{name}"\nseed = 3\n{extra}\n[defaults]\ntimeout_s = {timeout_s}\nrepetitions = {reps}\n'
            f'dataset = "toy"\nshapes = {shapes}\n\n[experiments.toy]\n{entries}\n'
            '[[experiments.toy.scenarios]]\nscenario = "toy-points"\n')
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path
