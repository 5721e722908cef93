"""Only what pyproject.toml cannot say: the wheel carries ``sounds/`` and ``models/`` as package data.

The fixed layout keeps ``walkaid/``, ``models/``, ``sounds/`` and ``tests/`` at the top of the
checkout, so the shipped files sit outside the package. Building copies them into the built
package as ``walkaid/_shipped/<folder>/``, where :mod:`walkaid.resources` finds them once
installed. An editable install needs no copy: it finds the checkout's own folders.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
# What a wheel ships: the warning sounds, the default model files and the checkpoint `walkaid adapt` fine-tunes
# (each under 20 MB), with their card.
SHIPPED = {"sounds": ("*.wav", "README.md"), "models": ("*.pt", "*.ckpt", "README.md")}


class BuildPyWithShippedFiles(build_py):
    """build_py, then the shipped files into ``<build>/walkaid/_shipped/``."""

    def run(self):
        super().run()
        if self.editable_mode:  # an editable install reads the checkout's folders
            return
        for folder, patterns in SHIPPED.items():
            target = Path(self.build_lib) / "walkaid" / "_shipped" / folder
            target.mkdir(parents=True, exist_ok=True)
            for pattern in patterns:
                for source in sorted((ROOT / folder).glob(pattern)):
                    shutil.copy2(source, target / source.name)


setup(cmdclass={"build_py": BuildPyWithShippedFiles})
