"""Repair the double release in pythonfmu 0.7's Linux binary at process exit.

``libpythonfmu-export.so`` keeps the embedded-interpreter state in a static
``std::shared_ptr<PyState> pyState`` and also resets it from an ``__attribute__((destructor))``
function, ``onLibraryUnload``, which calls ``finalizePythonInterpreter`` (``pyState = nullptr``).

* On ``dlclose`` the loader runs ``.fini_array`` in reverse: ``onLibraryUnload`` first (one release,
  the pointer is emptied), then the static destructor on an empty pointer. Correct.
* On ``exit()`` the static destructors registered with ``__cxa_atexit`` run first: the pointer is
  released and its 128-byte control block freed, but the destructor leaves the pointer's fields as
  they were. ``_dl_fini`` then calls ``onLibraryUnload``, which releases the freed block a second
  time: an atomic decrement 8 bytes into freed memory (valgrind: "Invalid read of size 4 ... inside
  a block of size 128 free'd" in ``finalizePythonInterpreter``). Where glibc keeps that chunk in a
  doubly linked bin, the decrement hits a list pointer and the process aborts at exit
  ("corrupted double-linked list").

The static destructor alone releases the pointer exactly once on both paths, so the repair turns
``onLibraryUnload`` into an immediate ``ret``: five bytes of one function, located by its symbol
and checked before they are changed. On Windows the DLL's ``DllMain`` runs before its static
destructors, which is the correct order, so the ``win64`` binary is left alone.
"""

from __future__ import annotations

import struct

#: mangled name of ``(anonymous namespace)::onLibraryUnload()`` in the pythonfmu export library
UNLOAD_HOOK = "_ZN12_GLOBAL__N_115onLibraryUnloadEv"

_ENDBR64 = bytes.fromhex("f30f1efa")
_JMP_REL32 = 0xE9  # the hook is a tail call: jmp finalizePythonInterpreter@plt
_RET_PADDED = bytes.fromhex("c390909090")  # ret, then the four bytes of the old jump offset as nops
_SHT_SYMTAB = 2
_EM_X86_64 = 62


class BinaryPatchError(RuntimeError):
    """The binary is not the pythonfmu 0.7 x86-64 library this repair was written for."""


def patch_unload_hook(image: bytes, name: str = "library") -> tuple[bytes, bool]:
    """Return ``image`` with ``onLibraryUnload`` reduced to ``ret``.

    Parameters
    ----------
    image : bytes
        The ELF shared library (``binaries/linux64/<model>.so`` of a pythonfmu FMU).
    name : str
        What to call the binary in error messages.

    Returns
    -------
    tuple of (bytes, bool)
        The repaired image and whether it was changed (``False`` when it was already repaired).

    Raises
    ------
    BinaryPatchError
        If the image is not a 64-bit little-endian x86-64 ELF file with a symbol table, has no
        ``onLibraryUnload``, or that function is not the expected tail call.
    """
    try:
        offset, size = _function_location(image, UNLOAD_HOOK, name)
    except (IndexError, ValueError, struct.error) as exc:  # a truncated or malformed image
        raise BinaryPatchError(f"{name}: not a readable ELF shared library ({exc})") from exc
    body = image[offset : offset + size]
    start = len(_ENDBR64) if body.startswith(_ENDBR64) else 0
    jump = body[start : start + len(_RET_PADDED)]
    if jump == _RET_PADDED:
        return image, False
    if len(jump) != len(_RET_PADDED) or jump[0] != _JMP_REL32:
        raise BinaryPatchError(
            f"{name}: {UNLOAD_HOOK} is {body.hex()}, not endbr64; jmp rel32 (pythonfmu 0.7.0); "
            "re-check the unload order of this pythonfmu version before building"
        )
    at = offset + start
    return image[:at] + _RET_PADDED + image[at + len(_RET_PADDED) :], True


def _function_location(image: bytes, symbol: str, name: str) -> tuple[int, int]:
    """File offset and size in bytes of ``symbol`` in an ELF64 little-endian image."""
    if image[:4] != b"\x7fELF" or image[4] != 2 or image[5] != 1:
        raise BinaryPatchError(f"{name}: not a 64-bit little-endian ELF file")
    (machine,) = struct.unpack_from("<H", image, 0x12)
    if machine != _EM_X86_64:
        raise BinaryPatchError(f"{name}: ELF machine {machine}, expected x86-64 ({_EM_X86_64})")
    (section_table,) = struct.unpack_from("<Q", image, 0x28)
    entry_size, count = struct.unpack_from("<HH", image, 0x3A)
    sections = [
        struct.unpack_from("<IIQQQQIIQQ", image, section_table + i * entry_size) for i in range(count)
    ]
    wanted = symbol.encode()
    for _, kind, _, _, sym_offset, sym_size, strtab_index, _, _, sym_entry in sections:
        if kind != _SHT_SYMTAB or sym_entry <= 0:
            continue
        strtab_offset = sections[strtab_index][4]
        for pos in range(sym_offset, sym_offset + sym_size, sym_entry):
            st_name, _, _, st_shndx, st_value, st_size = struct.unpack_from("<IBBHQQ", image, pos)
            end = image.index(b"\0", strtab_offset + st_name)
            if image[strtab_offset + st_name : end] != wanted:
                continue
            _, _, _, sh_addr, sh_offset, *_ = sections[st_shndx]
            return sh_offset + st_value - sh_addr, st_size
        raise BinaryPatchError(f"{name}: no symbol {symbol} (not the pythonfmu 0.7 export library)")
    raise BinaryPatchError(f"{name}: no symbol table (stripped binary)")
