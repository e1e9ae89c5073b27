"""Open an FMU file: check it, unpack it safely, read its model description."""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

from testbed.core.errors import ConfigurationError


@dataclass
class FmuArchive:
    """An unpacked FMU.

    Attributes
    ----------
    path : Path
        The ``.fmu`` file.
    unzipdir : Path
        Where it was unpacked.
    md : fmpy.model_description.ModelDescription
        The parsed model description.
    """

    path: Path
    unzipdir: Path
    md: object

    @property
    def fmi_major(self) -> int:
        return int(str(self.md.fmiVersion).split(".")[0])

    def variable(self, name: str):
        for v in self.md.modelVariables:
            if v.name == name:
                return v
        raise ConfigurationError(
            f"FMU {self.path.name!r} has no variable {name!r}"
            + _close(name, [v.name for v in self.md.modelVariables])
        )


def _close(name: str, names: list[str]) -> str:
    import difflib

    near = difflib.get_close_matches(name, names, n=3)
    return f"; did you mean {', '.join(map(repr, near))}?" if near else ""


def safe_extract(path: Path, dest: Path) -> None:
    """Unpack ``path`` into ``dest``, refusing members that would land outside it."""
    dest = dest.resolve()
    with zipfile.ZipFile(path) as zf:
        for info in zf.infolist():
            name = info.filename
            target = (dest / name).resolve()
            if "\\" in name or name.startswith("/") or ":" in name or not target.is_relative_to(dest):
                raise ConfigurationError(
                    f"FMU {path.name!r}: member {name!r} would be written outside the unpack folder; refusing it"
                )
        zf.extractall(dest)


def open_fmu(path: str | Path, dest: str | Path) -> FmuArchive:
    """Check and unpack an FMU into ``dest`` and parse its model description.

    Raises
    ------
    ConfigurationError
        When the file is missing, not a zip, unsafe, or its model description
        is invalid; the message names the file.
    """
    from fmpy import read_model_description

    path = Path(path)
    if not path.is_file():
        raise ConfigurationError(f"FMU file {str(path)!r} does not exist")
    if not zipfile.is_zipfile(path):
        raise ConfigurationError(f"FMU file {str(path)!r} is not a zip archive (corrupt or not an FMU)")
    # absolute: the FMU receives its resources folder as a file URI built from this path, and a relative one
    # makes fmi2Instantiate / fmi3InstantiateCoSimulation fail
    dest = Path(dest).resolve()
    dest.mkdir(parents=True, exist_ok=True)
    try:
        safe_extract(path, dest)
    except zipfile.BadZipFile as exc:
        raise ConfigurationError(f"FMU file {str(path)!r} is corrupt: {exc}") from None
    if not (dest / "modelDescription.xml").is_file():
        raise ConfigurationError(f"FMU file {str(path)!r} has no modelDescription.xml")
    try:
        md = read_model_description(str(dest), validate=True)
    except Exception as exc:  # fmpy raises plain Exceptions with the validation problems
        raise ConfigurationError(f"FMU file {str(path)!r}: invalid model description: {exc}") from None
    return FmuArchive(path, dest, md)
