"""Shared by the benchmarks: machine facts and the atomic write of a results JSON."""
from __future__ import annotations

import json
import os
import platform
import subprocess
from datetime import datetime, timezone
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "bench" / "results"


def context() -> dict:
    try:
        commit = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True, check=False).stdout.strip()
    except OSError:
        commit = ""
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = []
    return {"cpu_count": os.cpu_count(), "load_average_at_end": load,
            "python": platform.python_version(), "platform": platform.platform(),
            "commit": commit, "date": datetime.now(timezone.utc).isoformat(timespec="seconds")}


def write(name: str, result: dict, path: str | os.PathLike | None = None) -> Path:
    """``result`` with the machine facts to ``bench/results/<name>.json`` (or ``path``)."""
    out = Path(path) if path else RESULTS / f"{name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    # numpy scalars (np.bool_, np.float64) come from the study code: plain JSON values
    tmp.write_text(json.dumps({**result, "context": context()}, indent=2,
                              default=lambda v: v.item() if hasattr(v, "item") else str(v))
                   + "\n")
    os.replace(tmp, out)
    print(f"wrote {out}")
    return out
