"""What a shared library says about itself: format, architecture, exported and undefined symbols
and the libraries it needs (ELF through binutils' nm/readelf, PE through mingw's objdump, Mach-O
read here: the 64-bit header, LC_SYMTAB, LC_LOAD_DYLIB and LC_ID_DYLIB are enough for a dylib)."""

from __future__ import annotations

import re
import shutil
import struct
import subprocess
from dataclasses import dataclass
from pathlib import Path

MH_MAGIC_64 = 0xFEEDFACF
MH_DYLIB = 6
CPU_TYPES = {0x01000007: "x86_64", 0x0100000C: "arm64"}
_LC_SYMTAB, _LC_LOAD_DYLIB, _LC_ID_DYLIB = 0x2, 0xC, 0xD
_N_EXT, _N_TYPE, _N_SECT, _N_UNDF = 0x01, 0x0E, 0x0E, 0x0


@dataclass(frozen=True)
class MachO:
    """A 64-bit Mach-O file: type, CPU, exported and undefined symbols (undefined: symbol ->
    the library its two-level-namespace ordinal names), the dylibs it loads and its own install
    name (``LC_ID_DYLIB``)."""

    filetype: int
    cpu: str
    exported: frozenset[str]
    undefined: dict[str, str]
    dylibs: tuple[str, ...]
    install_name: str | None = None


def read_macho(data: bytes) -> MachO:
    magic, cputype, _, filetype, ncmds, _, _, _ = struct.unpack_from("<IiiIIIII", data, 0)
    if magic != MH_MAGIC_64:
        raise ValueError(f"not a 64-bit little-endian Mach-O file (magic {magic:#x})")
    offset, symtab, dylibs, install_name = 32, None, [], None
    for _ in range(ncmds):
        cmd, size = struct.unpack_from("<II", data, offset)
        if cmd == _LC_SYMTAB:
            symtab = struct.unpack_from("<IIII", data, offset + 8)
        elif cmd in (_LC_LOAD_DYLIB, _LC_ID_DYLIB):
            (name_at,) = struct.unpack_from("<I", data, offset + 8)
            name = data[offset + name_at:offset + size].split(b"\0", 1)[0].decode()
            if cmd == _LC_LOAD_DYLIB:
                dylibs.append(name)
            else:
                install_name = name
        offset += size
    if symtab is None:
        raise ValueError("no LC_SYMTAB")
    symoff, nsyms, stroff, _ = symtab
    exported, undefined = set(), {}
    for i in range(nsyms):
        strx, ntype, _, desc, _ = struct.unpack_from("<IBBHQ", data, symoff + 16 * i)
        name = data[stroff + strx:].split(b"\0", 1)[0].decode()
        name = name[1:] if name.startswith("_") else name  # C symbols carry a leading '_'
        if ntype & _N_EXT and ntype & _N_TYPE == _N_SECT:
            exported.add(name)
        elif ntype & _N_EXT and ntype & _N_TYPE == _N_UNDF:
            ordinal = (desc >> 8) & 0xFF
            undefined[name] = dylibs[ordinal - 1] if 0 < ordinal <= len(dylibs) else \
                f"ordinal {ordinal}"
    return MachO(filetype, CPU_TYPES.get(cputype, hex(cputype)), frozenset(exported),
                 undefined, tuple(dylibs), install_name)


def fmi_functions(header: Path, prefix: str) -> set[str]:
    """The function names an FMI ``fmi2Functions.h`` / ``fmi3Functions.h`` declares."""
    text = header.read_text()
    return set(re.findall(rf"#define ({prefix}\w+)\s+{prefix}FullName\(", text))


def elf_exports(path: Path, nm: str = "nm") -> set[str]:
    """Defined dynamic symbols of an ELF shared object."""
    out = subprocess.run([shutil.which(nm) or nm, "-D", "--defined-only", str(path)],
                         capture_output=True, text=True, check=True).stdout
    return {line.split()[-1] for line in out.splitlines() if line.strip()}


def pe_exports(path: Path, objdump: str = "x86_64-w64-mingw32-objdump") -> set[str]:
    """Names in the export table of a PE DLL."""
    out = subprocess.run([objdump, "-p", str(path)], capture_output=True, text=True,
                         check=True).stdout
    table = out.split("[Ordinal/Name Pointer] Table", 1)[-1]
    return set(re.findall(r"\]\s+(\w+)\s*$", table, flags=re.M))
