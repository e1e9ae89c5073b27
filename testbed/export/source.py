"""Find the block to export in a campaign file or a small block file.

The only call into the campaign layer is
:func:`testbed.campaign.blocks.resolve.block_from_file`, which builds the block;
everything else goes through the block's C form (``c_form``,
:mod:`testbed.native.cform`).  A block without one is refused with the
reason its kind gives (``c_form_refusal``) or, failing that, with its type.
"""

from __future__ import annotations

from pathlib import Path

from testbed.native.cform import ExportError, has_c_form


def load_filter(path: str | Path, block: str | None = None, run: str | int | None = None) -> tuple[str, object]:
    """The name and the exportable object (a block or filter with ``c_form``) of ``block`` in ``path``.

    Parameters
    ----------
    path : str or pathlib.Path
        A campaign file, or a block file with ``[blocks.NAME]`` tables only.
    block : str, optional
        The block; default the file's only safety-filter block.
    run : str or int, optional
        A run of the campaign's sweep (index or run id); default the file as written.

    Returns
    -------
    tuple
        ``(name, object)``: the block's name and the object whose ``c_form`` is exported.

    Raises
    ------
    ExportError
        When the block has no C form (Python-only controller, bypassed, not a filter).
    ConfigurationError
        When the file is invalid or names no (or several) filter blocks and ``block`` is not given.
    """
    name, obj, _ = _resolve(path, block, run)
    return name, obj


def _resolve(path, block, run, controller=None):
    from testbed.campaign.blocks.resolve import block_from_file

    res = block_from_file(Path(path), block, run)
    blk, cfg = res.block, res.config
    if controller is not None:
        ctrl = res.blocks.get(controller)
        if ctrl is None:
            raise ExportError(f"{path}: no block {controller!r} before {res.name!r} to export with it; blocks are "
                              f"{sorted(res.configs)}")
        with_ctrl = getattr(blk, "c_form_with", None)
        if not callable(with_ctrl):
            raise ExportError(f"block {res.name!r} ({type(blk).__name__}) cannot be exported together with a "
                              f"controller (its kind has no c_form_with)")
        return res.name, _With(blk, ctrl), res.step_size
    if getattr(cfg, "bypass", False) or getattr(blk, "bypass", False):
        raise ExportError(f"block {res.name!r} is configured with bypass = true (it passes the nominal command "
                          "through); export the filter itself (bypass = false)")
    obj = getattr(blk, "exportable", blk)
    refusal = getattr(obj, "c_form_refusal", None)
    reason = refusal() if callable(refusal) else None
    if reason or not has_c_form(obj):
        kind = getattr(cfg, "kind", type(blk).__name__)
        raise ExportError(f"block {res.name!r} ({kind!r}, {type(blk).__name__}) cannot be exported: "
                          f"{reason or 'its kind has no C form (no c_form())'}")
    return res.name, obj, res.step_size


class _With:
    """A filter block exported together with the controller it feeds (``c_form_with``)."""

    def __init__(self, blk, ctrl) -> None:
        self.blk, self.ctrl = blk, ctrl

    def c_form(self, *, step_size: float | None = None):
        return self.blk.c_form_with(self.ctrl)


def export_filter(path: str | Path, out: str | Path, *, fmi_version: int = 2, block: str | None = None,
                  run: str | int | None = None, step_size: float | None = None, controller: str | None = None):
    """``testbed export-filter``: load the block of ``path`` and write the FMU ``out``.

    ``controller`` names a block before it that the filter feeds (the MRAC of a reference filter): both are
    exported as one FMU (inputs: the command and the plant state; outputs: the control and the filter's signals).

    Parameters
    ----------
    path : str or pathlib.Path
        A campaign file, or a block file with ``[blocks.NAME]`` tables only.
    out : str or pathlib.Path
        The FMU to write; its stem is the model identifier.
    fmi_version : {2, 3}, optional
        The FMI version.
    block : str, optional
        The block; default the file's only safety-filter block.
    run : str or int, optional
        A run of the campaign's sweep (index or run id); default the file as written.
    step_size : float, optional
        The communication step the block is designed for [s]; default the file's (0.01 s for a block file
        without ``[simulation]``).
    controller : str, optional
        A block before ``block`` that the filter feeds, exported with it.

    Returns
    -------
    ExportedFilter
        What was written.

    Raises
    ------
    ExportError
        When the block (or the pair) has no C form, is bypassed, or the build fails.
    ConfigurationError
        When the file is invalid or the block is not found.
    """
    from testbed.export.fmu import export_fmu

    _, obj, step = _resolve(path, block, run, controller)
    return export_fmu(obj, out, fmi_version=fmi_version, step_size=step if step_size is None else step_size)
