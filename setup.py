"""Build hook: a wheel carries copies of the project's data folders (see testbed/resources.py)."""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
SHARED = ("aircraft", "fmus", "campaigns")


class BuildPyWithData(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return  # an editable install reads the repository's folders
        share = Path(self.build_lib) / "testbed" / "_share"
        for name in SHARED:
            dst = share / name
            if dst.exists():
                shutil.rmtree(dst)
            shutil.copytree(HERE / name, dst, ignore=shutil.ignore_patterns("build", "__pycache__", "*.fmu", "*.so"))


setup(cmdclass={"build_py": BuildPyWithData})
