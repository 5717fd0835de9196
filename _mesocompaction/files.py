"""Output files of the command lines: atomic writes and checks made before any work.

A result is written under a temporary name in its final folder and renamed onto
its final name only once complete, so a failed rewrite (disk full, a crash, a
SIGKILL) never truncates an earlier good file nor leaves a partial one under
the output's name.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import tempfile
from pathlib import Path

__all__ = ["atomic_path", "check_output_folder", "check_output_file"]


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    Write the file to the yielded path inside the ``with`` block. If the block
    raises, the temporary file is removed and ``path`` is left as it was.

    Parameters
    ----------
    path : str or path-like
        The final name of the file.

    Yields
    ------
    pathlib.Path
        A name in the same folder (``os.replace`` is atomic only within one
        file system) that ends with ``path``'s suffix, so writers that choose
        the format by extension (matplotlib's ``savefig``) still do.

    Examples
    --------
    >>> with atomic_path(out / "result.nc") as tmp:  # doctest: +SKIP
    ...     ds.to_netcdf(tmp)
    """
    path = Path(path)
    # A random name rather than mkstemp: the writer creates the file itself, with the
    # usual permissions (mkstemp's are 0600), and two writers never share a temp file.
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp{path.suffix}")
    try:
        yield tmp
        # Flush to disk before the rename, so a power cut cannot leave the final name empty.
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def check_output_folder(folder, what: str = "--out") -> Path:
    """Create ``folder`` if needed and check that files can be created in it.

    Parameters
    ----------
    folder : str or path-like
        The output folder.
    what : str
        How the message names the folder (the option that gave it).

    Returns
    -------
    pathlib.Path
        ``folder``, which now exists.

    Raises
    ------
    OSError
        If ``folder`` is an existing file, cannot be created or is not
        writable; the message names the folder.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise OSError(f"{what} {folder} must be a folder, but is an existing file")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        # Probe by creating a file: permission bits miss read-only mounts, ACLs and quotas.
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise OSError(f"{what} {folder} must be a writable folder: {exc.strerror or exc}") from None
    return folder


def check_output_file(path, what: str) -> Path:
    """Check that the file ``path`` can be written: not a folder, in a writable folder.

    Parameters
    ----------
    path : str or path-like
        The output file (which may exist: it is then replaced).
    what : str
        How the message names the file (the option that gave it).

    Returns
    -------
    pathlib.Path
        ``path``; its folder now exists.

    Raises
    ------
    OSError
        If ``path`` is a folder or its folder is unusable (see
        :func:`check_output_folder`); the message names the path.
    """
    path = Path(path)
    if path.is_dir():
        raise OSError(f"{what} {path} must be a file, but is an existing folder")
    check_output_folder(path.parent, f"{what} {path}: its folder")
    return path
