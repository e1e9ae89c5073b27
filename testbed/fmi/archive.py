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
    unzipdir : Path or None
        Where it was unpacked (None when only its model description was read).
    md : fmpy.model_description.ModelDescription
        The parsed model description.
    """

    path: Path
    unzipdir: Path | None
    md: object

    @property
    def fmi_major(self) -> int:
        """The FMI major version of the model description (2 or 3)."""
        return int(str(self.md.fmiVersion).split(".")[0])

    def variable(self, name: str):
        """The model variable called ``name``.

        Parameters
        ----------
        name : str
            Variable name.

        Returns
        -------
        fmpy ScalarVariable
            A :class:`ConfigurationError` naming close matches when there is none.
        """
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


#: Limits of what an FMU may unpack to: the total size of its members and the ratio of that to the archive's
#: compressed size (a zip bomb of 2 GiB in 2 MB has a ratio of 1000; program code and data compress 2-20x).
#: Override with the environment variables TESTBED_FMU_MAX_UNPACKED_MB and TESTBED_FMU_MAX_RATIO.
DEFAULT_MAX_UNPACKED_MB = 1024
DEFAULT_MAX_RATIO = 200.0


def unpack_limits() -> tuple[int, float]:
    """``(max_bytes, max_ratio)`` from the environment (TESTBED_FMU_MAX_UNPACKED_MB, TESTBED_FMU_MAX_RATIO)."""
    import os

    def num(var: str, default: float) -> float:
        text = os.environ.get(var)
        if text is None:
            return default
        try:
            v = float(text)
        except ValueError:
            raise ConfigurationError(f"{var} = {text!r} must be a number") from None
        if not v > 0:
            raise ConfigurationError(f"{var} = {text!r} must be positive")
        return v

    return int(num("TESTBED_FMU_MAX_UNPACKED_MB", DEFAULT_MAX_UNPACKED_MB) * 2**20), \
        num("TESTBED_FMU_MAX_RATIO", DEFAULT_MAX_RATIO)


def check_members(path: Path, zf: zipfile.ZipFile) -> None:
    """Refuse members that would land outside the unpack folder, links, and archives that unpack too big.

    Parameters
    ----------
    path : Path
        The FMU file, for messages.
    zf : zipfile.ZipFile
        The open archive.
    """
    import stat

    total = packed = 0
    for info in zf.infolist():
        name = info.filename
        if "\\" in name or name.startswith("/") or ":" in name or ".." in Path(name).parts:
            raise ConfigurationError(
                f"FMU {path.name!r}: member {name!r} would be written outside the unpack folder; refusing it")
        if stat.S_ISLNK(info.external_attr >> 16):
            raise ConfigurationError(f"FMU {path.name!r}: member {name!r} is a symbolic link; an FMU may not hold "
                                     "links (they can point anywhere on the machine)")
        total += info.file_size
        packed += info.compress_size
    max_bytes, max_ratio = unpack_limits()
    if total > max_bytes:
        raise ConfigurationError(
            f"FMU {path.name!r} would unpack to {total / 2**20:.1f} MiB, more than the limit of "
            f"{max_bytes / 2**20:.0f} MiB (set TESTBED_FMU_MAX_UNPACKED_MB to allow more)")
    ratio = total / max(packed, 1)
    if total > 2**20 and ratio > max_ratio:
        raise ConfigurationError(
            f"FMU {path.name!r} unpacks to {ratio:.0f} times its compressed size, more than the limit of "
            f"{max_ratio:g} (a zip bomb?; set TESTBED_FMU_MAX_RATIO to allow more)")


def safe_extract(path: Path, dest: Path) -> None:
    """Unpack ``path`` into ``dest`` after :func:`check_members`.

    Parameters
    ----------
    path : Path
        The FMU file.
    dest : Path
        The folder it is unpacked into.
    """
    dest = dest.resolve()
    with zipfile.ZipFile(path) as zf:
        check_members(path, zf)
        for info in zf.infolist():
            if not (dest / info.filename).resolve().is_relative_to(dest):
                raise ConfigurationError(f"FMU {path.name!r}: member {info.filename!r} would be written outside "
                                         "the unpack folder; refusing it")
        zf.extractall(dest)


def check_model_description_xml(path: Path, data: bytes) -> None:
    """Parse modelDescription.xml with entity resolution, DTD loading and network access off, explicitly.

    fmpy parses the file again with lxml's defaults; a document that declares a DOCTYPE (the carrier of
    entity expansion and external references) is refused here first, so that protection does not rest on
    a library default.

    Parameters
    ----------
    path : Path
        The FMU file, for messages.
    data : bytes
        The contents of modelDescription.xml.
    """
    from lxml import etree

    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False, dtd_validation=False,
                             huge_tree=False)
    try:
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as exc:
        raise ConfigurationError(f"FMU {path.name!r}: modelDescription.xml is not well-formed XML: {exc}") from None
    doc = root.getroottree().docinfo
    if doc.doctype or doc.internalDTD is not None or doc.externalDTD is not None:
        raise ConfigurationError(f"FMU {path.name!r}: modelDescription.xml declares a DOCTYPE; a model "
                                 "description has none (refused: entity expansion and external references)")


def _checked(path: str | Path) -> Path:
    path = Path(path)
    if path.is_dir():
        raise ConfigurationError(f"FMU file {str(path)!r} is a folder; an FMU is a .fmu file (a zip archive)")
    if not path.is_file():
        raise ConfigurationError(f"FMU file {str(path)!r} does not exist")
    if not zipfile.is_zipfile(path):
        raise ConfigurationError(f"FMU file {str(path)!r} is not a zip archive (corrupt or not an FMU)")
    try:
        with zipfile.ZipFile(path) as zf:
            check_members(path, zf)
            try:
                data = zf.read("modelDescription.xml")
            except KeyError:
                raise ConfigurationError(f"FMU file {str(path)!r} has no modelDescription.xml") from None
    except zipfile.BadZipFile as exc:
        raise ConfigurationError(f"FMU file {str(path)!r} is corrupt: {exc}") from None
    check_model_description_xml(path, data)
    return path


def _model_description(path: Path, source: str):
    from fmpy import read_model_description

    try:
        return read_model_description(source, validate=True)
    except Exception as exc:  # fmpy raises plain Exceptions with the validation problems
        raise ConfigurationError(f"FMU file {str(path)!r}: invalid model description: {exc}") from None


def read_fmu(path: str | Path) -> FmuArchive:
    """Check an FMU and parse its model description without unpacking it (``unzipdir`` is None).

    Parameters
    ----------
    path : str or Path
        The FMU file.

    Raises
    ------
    ConfigurationError
        As :func:`open_fmu`.
    """
    path = _checked(path)
    return FmuArchive(path, None, _model_description(path, str(path)))


def open_fmu(path: str | Path, dest: str | Path) -> FmuArchive:
    """Check and unpack an FMU into ``dest`` and parse its model description.

    Parameters
    ----------
    path : str or Path
        The FMU file.
    dest : str or Path
        The folder it is unpacked into.

    Raises
    ------
    ConfigurationError
        When the path is missing or a folder, the file is not a zip, unsafe (a member outside the folder, a
        link, more than the unpack limits: :func:`unpack_limits`), or its model description is invalid or
        declares a DOCTYPE; the message names the file.
    """
    path = _checked(path)
    # absolute: the FMU receives its resources folder as a file URI built from this path, and a relative one
    # makes fmi2Instantiate / fmi3InstantiateCoSimulation fail
    dest = Path(dest).resolve()
    dest.mkdir(parents=True, exist_ok=True)
    try:
        safe_extract(path, dest)
    except zipfile.BadZipFile as exc:
        raise ConfigurationError(f"FMU file {str(path)!r} is corrupt: {exc}") from None
    return FmuArchive(path, dest, _model_description(path, str(dest)))
