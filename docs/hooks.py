"""mkdocs hook: the pictures that live beside the code that makes them (the label page's
screenshots, the results' plots) are served by the site under the same paths, so a page links
them by its path in the repository, relative to the page (`bench/out/screenshots/label-desktop.png`
from a top-level page, `../experiments/repro/success_vs_preferences.png` from results/), and
nothing is copied into docs/."""

from __future__ import annotations

from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parent.parent
PICTURES = ["bench/out/screenshots/*.png", "experiments/*/*.png"]


def on_files(files, config):
    for pattern in PICTURES:
        for path in sorted(ROOT.glob(pattern)):
            rel = path.relative_to(ROOT).as_posix()
            if files.get_file_from_path(rel) is None:
                files.append(File(rel, src_dir=str(ROOT), dest_dir=config["site_dir"],
                                  use_directory_urls=config["use_directory_urls"]))
    return files
