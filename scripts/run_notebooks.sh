#!/usr/bin/env bash
# Execute every notebook top to bottom and write the executed copies (outputs, figures) into
# runs/notebooks/; the notebooks in git stay without outputs (README, "Notebooks").
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p runs/notebooks
for nb in notebooks/*.ipynb; do
  echo "executing $nb"
  .venv/bin/python - "$nb" <<'PY'
import sys
from pathlib import Path

import nbformat
from nbclient import NotebookClient

path = Path(sys.argv[1])
nb = nbformat.read(path, as_version=4)
NotebookClient(nb, timeout=1200, kernel_name="python3",
               resources={"metadata": {"path": str(path.parent)}}).execute()
nbformat.write(nb, Path("runs/notebooks") / path.name)
PY
done
