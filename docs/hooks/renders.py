"""MkDocs hook: serve the repository's renders/ (the demo GIF, the figures) as part of the site.

Pages link to them as ``renders/figures/NAME.png`` relative to docs/, so the images live in one
place, where ``swarm render`` and ``swarm plot`` write them, and a missing one fails ``--strict``.
"""

from __future__ import annotations

from pathlib import Path

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[2]
PATTERNS = ("renders/*.gif", "renders/figures/*.png")


def on_files(files: Files, config) -> Files:
    """Add every file under renders/ that a page may show."""
    for pattern in PATTERNS:
        for path in sorted(ROOT.glob(pattern)):
            rel = path.relative_to(ROOT).as_posix()
            if files.get_file_from_path(rel) is None:
                files.append(File(rel, str(ROOT), config["site_dir"], config["use_directory_urls"]))
    return files
