"""The caches' policy (flexdesign.cache): bounded, least recently used evicted, keyed by tuples,
every cache in the registry, a hit returns the same object, clear_caches empties them all."""

from __future__ import annotations

import importlib
import pkgutil
import re
from pathlib import Path

import pytest

from flexdesign.cache import LruCache, caches, clear_caches, memoize
from flexdesign.params import load_params

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("flexdesign", "flexdesign.analysis", "flexdesign.fmu", "flexdesign.derivation")
#: The search of the house issue for hand-made caches: module-level dicts and functools caches.
HAND_MADE = re.compile(r"^_[A-Za-z_]*(: dict.*)? *= *\{\}|^.*(lru_cache|functools\.cache).*$", re.M)
#: What the theory layer may keep (it imports nothing of the numeric package, flexdesign.cache
#: included): constant tables with an explicit bound, said so on the line.
THEORY_TABLE = re.compile(r"^(@lru_cache\(maxsize=\d+\)  # a constant table, .*|from functools "
                          r"import lru_cache)$")


def _modules():
    """Every module of the four packages, imported (the CLI's ``__main__`` is not run)."""
    out = []
    for name in PACKAGES:
        package = importlib.import_module(name)
        out.append(package)
        for info in pkgutil.walk_packages(package.__path__, name + "."):
            if not info.name.endswith("__main__"):
                out.append(importlib.import_module(info.name))
    return out


def _module_caches(module) -> list[LruCache]:
    found = []
    for value in vars(module).values():
        cache = value if isinstance(value, LruCache) else getattr(value, "cache", None)
        if isinstance(cache, LruCache) and (cache is value or value.__module__ == module.__name__):
            found.append(cache)
    return found


def test_filling_a_cache_past_its_bound_evicts_the_least_recently_used():
    cache = LruCache("test.bound", holds="squares by (n,)", maxsize=3)
    for n in range(3):
        cache.get((n,), lambda n=n: n * n)
    cache.get((0,), lambda: pytest.fail("(0,) is cached"))  # (0,) is now the most recent
    cache.get((3,), lambda: 9)
    assert len(cache) == 3
    assert (1,) not in cache, "the least recently used entry was not the one evicted"
    assert cache.keys() == [(2,), (0,), (3,)]
    for n in range(100):
        cache.get((n, "more"), lambda: None)
        assert len(cache) <= 3
    assert (cache.hits, cache.misses) == (1, 104)


def test_a_hit_returns_the_same_object_and_builds_once():
    cache = LruCache("test.same", holds="lists by (name,)", maxsize=2)
    built = []

    def build():
        built.append(1)
        return ["value"]

    first = cache.get(("a",), build)
    assert cache.get(("a",), build) is first
    assert built == [1]
    assert cache.info().size == 1 and cache.info().hits == 1


def test_a_failed_build_keeps_nothing():
    cache = LruCache("test.fail", holds="nothing", maxsize=2)
    with pytest.raises(ZeroDivisionError):
        cache.get(("x",), lambda: 1 / 0)
    assert ("x",) not in cache and len(cache) == 0


@pytest.mark.parametrize("key, rule", [("a", "must be a tuple"), ([1], "must be a tuple"),
                                       (([1],), "must be hashable")])
def test_a_key_must_be_a_hashable_tuple(key, rule):
    cache = LruCache("test.keys", holds="nothing", maxsize=2)
    with pytest.raises(TypeError, match=f"cache test.keys: a key {rule}"):
        cache.get(key, lambda: None)


@pytest.mark.parametrize("maxsize", [0, -1, 2.0, True, None])
def test_the_bound_is_an_integer_of_at_least_one(maxsize):
    with pytest.raises(ValueError, match="cache test.size: maxsize must be an integer >= 1"):
        LruCache("test.size", holds="nothing", maxsize=maxsize)


def test_memoize_keys_by_the_arguments_and_keeps_its_bound():
    calls = []

    @memoize("test.memoize", holds="pairs by (a, b)", maxsize=2)
    def pair(a, b=0):
        calls.append((a, b))
        return [a, b]

    assert pair(1) is pair(1)
    assert pair(1, b=2) == [1, 2] and pair(1) is not pair(1, b=2)
    pair(3)  # evicts pair(1), the least recently used
    assert len(pair.cache) == 2
    pair(1)
    assert calls == [(1, 0), (1, 2), (3, 0), (1, 0)]
    assert pair.__name__ == "pair" and "test.memoize" in {c.name for c in caches()}
    assert pair(True) is not pair(1) and pair(1.0) is not pair(1)  # the types are in the key


def test_no_module_keeps_a_hand_made_cache():
    """The house issue's search finds nothing but the cache module itself and the theory's
    bounded constant tables."""
    offenders = []
    for folder in ("flexdesign", "analysis", "fmu", "derivation"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path != ROOT / "flexdesign" / "cache.py":
                for m in HAND_MADE.finditer(path.read_text(encoding="utf-8")):
                    if not (folder == "derivation" and THEORY_TABLE.match(m.group(0))):
                        offenders.append(f"{path.relative_to(ROOT)}: {m.group(0)}")
    assert offenders == []


def test_the_registry_lists_every_cache_of_every_module_with_a_bound_and_what_it_holds():
    found = {c.name: c for m in _modules() for c in _module_caches(m)}
    registered = {c.name: c for c in caches() if not c.name.startswith("test.")}
    assert set(found) == set(registered)
    assert {"closedloop.loops", "closedloop.plant_jacobians", "simulate.chunk_functions",
            "simulate.runners", "batch.prepared_loops", "analysis.linearize.functions",
            "controllers.lqg.designs", "plant.mode_shapes"} <= set(registered)
    for name, info in registered.items():
        assert info.maxsize >= 1 and info.size <= info.maxsize and info.holds, name
        assert found[name].maxsize == info.maxsize


@pytest.fixture
def kept_caches():
    """Every cache's entries, put back after the test: a cleared cache would make the tests after
    this one rebuild what they share (loops, derivations)."""
    import flexdesign.cache as fc

    saved = {name: cache.items() for name, cache in fc._REGISTRY.items()}
    yield
    for name, items in saved.items():
        cache = fc._REGISTRY.get(name)
        for key, value in items if cache is not None else ():
            cache.put(key, value)


def test_a_loop_of_the_same_structure_is_the_same_object_and_clear_caches_empties_all(kept_caches):
    from flexdesign.closedloop import sampled_loop, structure_key

    _modules()
    params = load_params(None)
    other = params.with_overrides({"plant": {"J_h": 0.31}, "sensors": {"noise_seed": 7}})
    delayed = params.with_overrides({"sensors": {"computation_delay": 2}})
    assert structure_key(other) == structure_key(params) != structure_key(delayed)
    assert sampled_loop(other).step is sampled_loop(params).step
    assert sampled_loop(delayed).step is not sampled_loop(params).step
    assert any(c.size for c in caches())
    clear_caches()
    assert [(c.name, c.size) for c in caches() if c.size] == []
    assert all(c.hits == c.misses == 0 for c in caches())

