"""Mission files shipped with mintime (the paper's Tables II and III)."""

from pathlib import Path

MISSIONS_DIR = Path(__file__).resolve().parent


def shipped(name: str) -> Path:
    """Path of a shipped mission by name (``paper_2d``) or file name."""
    path = MISSIONS_DIR / (name if name.endswith(".toml") else f"{name}.toml")
    if not path.is_file():
        names = ", ".join(sorted(p.stem for p in MISSIONS_DIR.glob("*.toml")))
        raise FileNotFoundError(f"no shipped mission {name!r}; shipped: {names}")
    return path
