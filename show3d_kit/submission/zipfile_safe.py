"""Safe reading of a submission zip (docs/format.md "The submission": ``predictions.jsonl`` at the root).

Nothing is ever extracted to disk: the one member is read into memory, with a
byte limit. A zip is refused, with one line naming it, when

- it is not a zip, or has no ``predictions.jsonl`` at its root (a copy in a
  folder inside the zip does not count; the message says where it was found);
- any member name would unpack outside its folder (``../x``, ``/abs``, ``C:\\x``,
  backslashes), even one the kit would not read;
- any member is a symbolic link (``unzip`` would recreate it, pointing anywhere) or
  another special file (a device, a FIFO): only plain files and folders are allowed;
- the member is encrypted or uses a compression method other than stored/deflate;
- the declared size of the member exceeds ``max_bytes`` or its declared
  compression ratio exceeds ``max_ratio`` (a zip bomb), or reading yields more
  bytes than declared.
"""

from __future__ import annotations

import stat
import zipfile
import zlib
from pathlib import Path, PurePosixPath

from show3d_kit.constants import SUBMISSION_MEMBER
from show3d_kit.errors import KitError

#: The real 20,042-frame submission is about 55 MB of text; a generous limit.
MAX_MEMBER_BYTES = 1 << 30
#: Deflate of this kit's predictions.jsonl reaches a few x (random values) to
#: ~30x (all zeros); a ratio above this is refused as a zip bomb.
MAX_COMPRESSION_RATIO = 200.0
#: Small members are exempt from the ratio check (a ratio means little there).
RATIO_EXEMPT_BYTES = 1 << 20
_CHUNK = 1 << 20


def unsafe_member_name(name: str) -> bool:
    """True when ``name`` would unpack outside the folder it is extracted to."""
    if not name or name.startswith(("/", "\\")) or "\\" in name or "\x00" in name:
        return True
    if len(name) >= 2 and name[1] == ":":  # a Windows drive letter
        return True
    return any(part == ".." for part in PurePosixPath(name).parts)


def special_member_kind(info: zipfile.ZipInfo) -> str | None:
    """``"a symbolic link"`` (or another special file's kind) when the member's Unix mode
    (the high 16 bits of its external attributes, what ``unzip`` restores) is not that of a
    plain file or folder; None for those and for members that record no file type."""
    kind = stat.S_IFMT(info.external_attr >> 16)
    if kind in (0, stat.S_IFREG, stat.S_IFDIR):
        return None
    names = {
        stat.S_IFLNK: "a symbolic link",
        stat.S_IFCHR: "a character device",
        stat.S_IFBLK: "a block device",
        stat.S_IFIFO: "a FIFO",
        stat.S_IFSOCK: "a socket",
    }
    return names.get(kind, f"a special file (mode {kind:o})")


def read_submission_member(
    path: str | Path,
    member: str = SUBMISSION_MEMBER,
    *,
    max_bytes: int = MAX_MEMBER_BYTES,
    max_ratio: float = MAX_COMPRESSION_RATIO,
) -> bytes:
    """The bytes of ``member`` at the root of the zip ``path``, read safely (module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise KitError("submission zip not found", path=path)
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as err:
        raise KitError(f"not a readable zip file ({err})", path=path) from None
    with zf:
        infos = zf.infolist()
        for info in infos:
            if unsafe_member_name(info.filename):
                raise KitError(
                    f"member {info.filename!r} would unpack outside its folder; refusing the zip",
                    path=path,
                )
            special = special_member_kind(info)
            if special is not None:
                raise KitError(
                    f"member {info.filename!r} is {special}, not a plain file; refusing the zip "
                    "(unzip would recreate it)",
                    path=path,
                )
        matches = [i for i in infos if i.filename == member]
        if not matches:
            elsewhere = [i.filename for i in infos if PurePosixPath(i.filename).name == member]
            hint = (
                f" (found {elsewhere[0]!r}: it must be at the root, not in a folder)"
                if elsewhere
                else ""
            )
            raise KitError(f"no {member} at the root of the zip{hint}", path=path)
        if len(matches) > 1:
            raise KitError(f"{member} appears {len(matches)} times in the zip", path=path)
        info = matches[0]
        where = member
        if info.flag_bits & 0x1:
            raise KitError("member is encrypted", path=path, where=where)
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise KitError(
                f"compression method {info.compress_type} is not allowed (stored or deflate)",
                path=path,
                where=where,
            )
        if info.file_size > max_bytes:
            raise KitError(
                f"declared size {info.file_size} bytes exceeds the limit of {max_bytes}",
                path=path,
                where=where,
            )
        ratio = info.file_size / max(info.compress_size, 1)
        if info.file_size > RATIO_EXEMPT_BYTES and ratio > max_ratio:
            raise KitError(
                f"compression ratio {ratio:.0f}:1 exceeds {max_ratio:.0f}:1 (zip bomb?); refusing it",
                path=path,
                where=where,
            )
        limit = min(info.file_size, max_bytes)
        chunks: list[bytes] = []
        total = 0
        try:
            with zf.open(info) as fh:
                while True:
                    block = fh.read(min(_CHUNK, limit + 1 - total))
                    if not block:
                        break
                    chunks.append(block)
                    total += len(block)
                    if total > limit:
                        raise KitError(
                            "member is larger than its declared size; refusing it",
                            path=path,
                            where=where,
                        )
        except (
            zipfile.BadZipFile,
            zlib.error,
            NotImplementedError,
            OSError,
            EOFError,
            ValueError,
        ) as err:
            # CRC errors, truncation, a corrupt deflate stream, an unsupported compression
            raise KitError(f"cannot read member ({err})", path=path, where=where) from None
        return b"".join(chunks)
