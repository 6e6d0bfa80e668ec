"""A tree's state for "nothing was replaced" checks: shared by ``test_io.py`` and
``test_cli_paths.py``."""

import os
import stat
from pathlib import Path


def tree_state(root) -> dict:
    """Every entry under ``root`` (links not followed), by path: a link's target and inode,
    a file's bytes, inode and link count, anything else its file type and inode."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = os.path.join(dirpath, name)
            st = os.lstat(p)
            if stat.S_ISLNK(st.st_mode):
                out[p] = ("link", os.readlink(p), st.st_ino)
            elif stat.S_ISREG(st.st_mode):
                out[p] = ("file", Path(p).read_bytes(), st.st_ino, st.st_nlink)
            else:
                out[p] = ("other", stat.S_IFMT(st.st_mode), st.st_ino)
    return out
