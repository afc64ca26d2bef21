"""In-process caches: one bounded type, one registry, one policy.

The policy
----------
- **What is cached.** What is built once per *structure* of the model and serves every parameter
  set of that structure: the loops' CasADi functions, the compiled loops and their runners, the
  plant's and the controller's Jacobian functions, the laws loaded from files.  Besides those, a
  few results that are functions of numbers alone and that a study asks for again and again (link
  calibrations, mode shapes, LQG designs, a study's nominal design).
- **Keyed by what.** An explicit key: a hashable tuple built by one function per concept, never a
  tuple assembled by hand at the call site.  The loops use
  :func:`flexdesign.closedloop.structure_key`, the plant's Jacobians
  :func:`flexdesign.closedloop.plant_jacobians_key` (:attr:`flexdesign.plant.Plant.structure`
  and the parameter names), the linear model's functions ``flexdesign.analysis.linearize.
  _structure``, a law its spec (``controllers.loader._law_key``); a function memoised with
  :func:`memoize` is keyed by its arguments.  A key that is not a hashable tuple is refused
  (``TypeError`` naming the cache and the rule).
- **Bounded.** Every cache has a maximum number of entries (``maxsize``, stated where the cache
  is made and listed by :func:`caches`); past it, the least recently used entry is evicted.  A
  study of 10 000 runs with drawn structures (N, the friction model, the velocity estimator, the
  computation delay, ...) must not grow memory without limit: a structure's loop and linear
  model hold 0.1 to 2 MB (N = 1 to 12, measured), and an unbounded cache keeps every structure
  ever drawn.  The bounds are well above the structures one study uses at a time, so its
  repeated runs still hit.
- **Listed and cleared.** :func:`caches` lists every cache (name, what it holds, bound, current
  size, hits and misses); :func:`clear_caches` empties them all (tests).

Not under this policy: the derivations of the theory (``flexdesign.derivation``), constant
tables kept with ``functools.lru_cache(maxsize=...)`` (1, or the arguments asked for), because the
theory layer imports nothing of the numeric package, this module included; the compiled
libraries on disk (:func:`flexdesign.compile.cache_dir`) and the FMU binaries
(:mod:`flexdesign.fmu.build`), content-addressed files that outlive a process; and the
per-object memo of a :class:`flexdesign.system.SymbolicSystem`, which lives and dies with its
object.

- :class:`LruCache` - the one cache type: ``cache.get(key, build)``.
- :func:`memoize` - an :class:`LruCache` around a function, keyed by its arguments.
- :class:`CacheInfo`, :func:`caches`, :func:`clear_caches` - the registry.
"""

from __future__ import annotations

import functools
import threading
import weakref
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterator
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

__all__ = ["LruCache", "CacheInfo", "memoize", "caches", "clear_caches"]

V = TypeVar("V")

#: The registry itself, by name.  Weak: a cache that nothing holds any more (one made inside a
#: function, a test's) leaves it; the module-level caches live as long as their modules.
_REGISTRY: weakref.WeakValueDictionary[str, LruCache[Any]] = weakref.WeakValueDictionary()
_MISSING, _UNHASHABLE = object(), object()


@dataclass(frozen=True)
class CacheInfo:
    """One cache of the registry (:func:`caches`).

    Attributes
    ----------
    name : str
        Dotted name, ``<module>.<what>`` (e.g. ``closedloop.loops``).
    holds : str
        What an entry is and what keys it.
    maxsize : int
        The bound: entries kept at most.
    size : int
        Entries now.
    hits, misses : int
        Look-ups that found their entry, and those that built it, since the cache was made or last
        cleared.
    """

    name: str
    holds: str
    maxsize: int
    size: int
    hits: int
    misses: int


class LruCache(Generic[V]):
    """A bounded cache, least recently used entry evicted first, entered in the registry.

    Parameters
    ----------
    name : str
        Its name in the registry (``<module>.<what>``).  A module reloaded makes its caches anew:
        the new one replaces the old one of the same name.
    holds : str
        What an entry is and what keys it (one line, listed by :func:`caches`).
    maxsize : int
        Entries kept at most (>= 1).

    Notes
    -----
    A look-up and its bookkeeping hold a lock, the build does not: two threads that miss the
    same key at once may both build it, and the second one's value is kept (a build is a pure
    function of its key).  Nested caches (a loop's build asks the plant's Jacobians) never wait
    on each other.
    """

    def __init__(self, name: str, *, holds: str, maxsize: int) -> None:
        if isinstance(maxsize, bool) or not isinstance(maxsize, int) or maxsize < 1:
            raise ValueError(f"cache {name}: maxsize must be an integer >= 1, got {maxsize!r}")
        self.name, self.holds, self.maxsize = name, holds, maxsize
        self._entries: OrderedDict[tuple, V] = OrderedDict()
        self._lock = threading.Lock()
        self.hits = self.misses = 0
        _REGISTRY[name] = self

    def _checked(self, key: Any) -> tuple:
        """``key`` if it is a hashable tuple, else TypeError naming the cache and the rule."""
        if not isinstance(key, tuple):
            raise TypeError(f"cache {self.name}: a key must be a tuple (built by the concept's "
                            f"key function), got {type(key).__name__}")
        try:
            hash(key)
        except TypeError as exc:
            raise TypeError(f"cache {self.name}: a key must be hashable, got {key!r:.200} "
                            f"({exc})") from None
        return key

    def get(self, key: tuple, build: Callable[[], V]) -> V:
        """The entry of ``key``, built by ``build()`` on a miss (and kept, evicting the least
        recently used entry past ``maxsize``); a hit returns the same object."""
        if not isinstance(key, tuple):
            self._checked(key)
        with self._lock:
            try:
                value = self._entries.get(key, _MISSING)
            except TypeError:  # unhashable: said by _checked, outside the lock
                value = _UNHASHABLE
            else:
                if value is not _MISSING:
                    self._entries.move_to_end(key)
                    self.hits += 1
                    return value
                self.misses += 1
        if value is _UNHASHABLE:
            self._checked(key)
        value = build()
        self.put(key, value)
        return value

    def peek(self, key: tuple) -> V | None:
        """The entry of ``key`` (marked recently used), or None; counts no hit or miss."""
        key = self._checked(key)
        with self._lock:
            value = self._entries.get(key, _MISSING)
            if value is _MISSING:
                return None
            self._entries.move_to_end(key)
            return value

    def put(self, key: tuple, value: V) -> None:
        """Keep ``value`` as the entry of ``key`` (the most recently used one)."""
        key = self._checked(key)
        with self._lock:
            self._entries[key] = value
            self._entries.move_to_end(key)
            while len(self._entries) > self.maxsize:
                self._entries.popitem(last=False)

    def clear(self) -> None:
        """Drop every entry and reset the counts."""
        with self._lock:
            self._entries.clear()
            self.hits = self.misses = 0

    def keys(self) -> list[tuple]:
        """The keys, least recently used first."""
        with self._lock:
            return list(self._entries)

    def items(self) -> list[tuple[tuple, V]]:
        """The entries as (key, value), least recently used first."""
        with self._lock:
            return list(self._entries.items())

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._entries

    def __iter__(self) -> Iterator[tuple]:
        return iter(self.keys())

    def info(self) -> CacheInfo:
        """This cache's row of the registry."""
        return CacheInfo(self.name, self.holds, self.maxsize, len(self), self.hits, self.misses)

    def __repr__(self) -> str:
        return f"LruCache({self.name!r}, {len(self)}/{self.maxsize} entries)"


def memoize(name: str, *, holds: str, maxsize: int) -> Callable[[Callable[..., V]], Callable[..., V]]:
    """Decorator: the function's results in an :class:`LruCache` keyed by its arguments.

    The key is ``(args, sorted keyword items, types of args)``: every argument must be
    hashable, and ``f(1)``, ``f(1.0)`` and ``f(True)`` are three entries.  The wrapper
    has the cache as its ``cache`` attribute.  For a constant table (a derivation of the theory,
    a table of n modes) the bound is the number of arguments it is asked for.

    Parameters
    ----------
    name, holds, maxsize
        As :class:`LruCache`.
    """
    def decorate(fun: Callable[..., V]) -> Callable[..., V]:
        cache: LruCache[V] = LruCache(name, holds=holds, maxsize=maxsize)

        @functools.wraps(fun)
        def wrapper(*args: Any, **kwargs: Any) -> V:
            key = (args, tuple(sorted(kwargs.items())), tuple(type(a) for a in args))
            return cache.get(key, lambda: fun(*args, **kwargs))

        wrapper.cache = cache  # type: ignore[attr-defined]
        return wrapper
    return decorate


def caches() -> list[CacheInfo]:
    """Every cache alive (those of the modules imported so far), by name."""
    alive = dict(_REGISTRY.items())
    return [alive[name].info() for name in sorted(alive)]


def clear_caches() -> None:
    """Empty every cache of the registry (tests: a cold start without a new process)."""
    for cache in list(_REGISTRY.values()):
        cache.clear()
