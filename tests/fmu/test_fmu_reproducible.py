"""FMU binaries carry nothing of the machine that built them, and the same sources give the same
bytes on a rebuild (issue 26, item 10): built twice from the toy FMU's sources in two caches at
different paths, from two working folders."""

from __future__ import annotations

import zipfile

import pytest

from flexdesign.fmu.build import binary_member, compile_binary
from flexdesign.fmu.platforms import host_platform

from .binaries import read_macho
from .test_fmu_platforms import AVAILABLE


def _sources(fmu) -> dict[str, bytes]:
    with zipfile.ZipFile(fmu) as z:
        return {n.removeprefix("sources/"): z.read(n) for n in z.namelist()
                if n.startswith("sources/") and n.endswith((".c", ".h"))}


def _twice(sources, platform, tmp_path, monkeypatch) -> tuple[bytes, bytes, list[str]]:
    built, roots = [], []
    for folder in ("a", "b/a/much/longer/cache/path"):
        root = tmp_path / folder
        roots.append(str(root))
        root.mkdir(parents=True)
        monkeypatch.setenv("FLEXDESIGN_CACHE", str(root))
        monkeypatch.chdir(root)
        built.append(compile_binary(sources, layer="fd_fmi3.c", identifier="toy",
                                    platform=platform).read_bytes())
    return built[0], built[1], roots


def test_the_native_binary_is_the_same_on_a_rebuild_and_names_no_build_path(toy_fmu, tmp_path,
                                                                          monkeypatch):
    """The binary the session's toy FMU ships, rebuilt in another cache from another folder."""
    root = tmp_path / "another" / "cache"
    root.mkdir(parents=True)
    monkeypatch.setenv("FLEXDESIGN_CACHE", str(root))
    monkeypatch.chdir(root)
    rebuilt = compile_binary(_sources(toy_fmu), layer="fd_fmi3.c", identifier="toy").read_bytes()
    with zipfile.ZipFile(toy_fmu) as z:
        shipped = z.read(binary_member("toy", 3))
    assert rebuilt == shipped
    assert str(tmp_path).encode() not in rebuilt


@pytest.mark.slow
@pytest.mark.parametrize("platform", [p for p in AVAILABLE if p != host_platform()])
def test_cross_binaries_are_the_same_on_a_rebuild_and_name_no_build_path(
        toy_fmu, tmp_path, monkeypatch, platform):
    """mingw stamped the link time and hashed the output path into the image base; zig cc wrote
    the output path as the dylib's install name and the build folder into its debug map."""
    first, second, roots = _twice(_sources(toy_fmu), platform, tmp_path, monkeypatch)
    assert first == second
    for text in (*roots, str(tmp_path)):
        assert text.encode() not in first
    if platform.endswith("-darwin"):
        assert read_macho(first).install_name == "@rpath/toy.dylib"
