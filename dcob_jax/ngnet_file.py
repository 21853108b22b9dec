"""The NGnet as a file holds it: :class:`NGnetUnits` and the original ``.dat`` text format
(`navigation.md` §9.3, `ngnet_em.md` §6.7).

:class:`NGnetUnits` is the one public NGnet: M units with centres μ_i, inverse covariances Σ_i⁻¹
and, for a trained set, the local linear models W̃_i and output variances σ_i². It is what a
``.dat`` file holds, what :func:`dcob_jax.bf.fit` returns and what a run loads; ``.basis_set()``
gives the learner's feature map, a :class:`dcob_jax.ngnet.BasisSet` (the input Gaussians with the
quantities derived from them once for eqs. 1–3; a derived form, not a second unit type). The EM's
working form of the same units is :class:`dcob_jax.bf.units.UnitSlots`.

Grammar of the format (whitespace-separated tokens; line breaks and indentation carry no meaning):

    file   := unit* 'end'
    unit   := 'TGaussianUnit' <index> item* 'end'
    item   := 'Wt' matrix | 'mu' vector | 'invSigma' matrix | 'sig2' <number>
    matrix := 'rows' R 'cols' C ('row' r v_0 … v_{C−1}){R} 'end'
    vector := 'dim1' N ('val' i v){N} 'end'

Σ⁻¹ (not Σ) is stored. Numbers are parsed as float64 and written with 17 significant digits, so a
load → write → load round trip reproduces every array exactly. NumPy only (no JAX).
"""

from __future__ import annotations

import hashlib
import os
from typing import Iterator, NamedTuple

import numpy as np

from dcob_jax.ngnet import BasisSet, make_basis_set


class NGnetUnits(NamedTuple):
    """M NGnet units (NumPy float64). ``wt`` and ``sig2`` are None for an input-only set.

    mu:        (M, N)        centres μ_i
    inv_sigma: (M, N, N)     Σ_i⁻¹, as stored (not symmetrised)
    wt:        (M, D, K)     local linear models W̃_i, K = N + U + 1 (columns x, u, 1), or None
    sig2:      (M,)          output-noise variances σ_i², or None
    """

    mu: np.ndarray
    inv_sigma: np.ndarray
    wt: np.ndarray | None
    sig2: np.ndarray | None

    @property
    def num_units(self) -> int:
        return int(self.mu.shape[0])

    def basis_set(self, name: str = "NGnet file") -> BasisSet:
        """The input Gaussians as the learner's feature map (eqs. 1–3)."""
        return make_basis_set(self.mu, self.inv_sigma, name=name)


def units_from_basis(basis: BasisSet, wt=None, sig2=None) -> NGnetUnits:
    """An :class:`NGnetUnits` with the centres and Σ⁻¹ of ``basis`` (and W̃, σ² if given)."""
    return NGnetUnits(np.asarray(basis.mu), np.asarray(basis.inv_sigma),
                      None if wt is None else np.asarray(wt),
                      None if sig2 is None else np.asarray(sig2))


class _Tokens:
    def __init__(self, text: str, source: str):
        self._toks = text.split()
        self._i = 0
        self.source = source

    def next(self, what: str) -> str:
        if self._i >= len(self._toks):
            raise ValueError(f"{self.source}: unexpected end of file, expected {what}")
        tok = self._toks[self._i]
        self._i += 1
        return tok

    def expect(self, word: str) -> None:
        tok = self.next(repr(word))
        if tok != word:
            raise ValueError(f"{self.source}: expected {word!r}, got {tok!r} (token {self._i})")

    def number(self, what: str) -> float:
        tok = self.next(what)
        try:
            return float(tok)
        except ValueError:
            raise ValueError(f"{self.source}: expected a number for {what}, got {tok!r}") from None

    def integer(self, what: str) -> int:
        tok = self.next(what)
        try:
            return int(tok)
        except ValueError:
            raise ValueError(f"{self.source}: expected an integer for {what}, got {tok!r}") from None


def _read_matrix(t: _Tokens, what: str) -> np.ndarray:
    t.expect("rows")
    r = t.integer(f"{what} rows")
    t.expect("cols")
    c = t.integer(f"{what} cols")
    if r < 0 or c < 0:
        raise ValueError(f"{t.source}: {what} has negative size {r}×{c}")
    out = np.empty((r, c))
    for i in range(r):
        t.expect("row")
        idx = t.integer(f"{what} row index")
        if idx != i:
            raise ValueError(f"{t.source}: {what} row index {idx}, expected {i}")
        for j in range(c):
            out[i, j] = t.number(f"{what}[{i},{j}]")
    t.expect("end")
    return out


def _read_vector(t: _Tokens, what: str) -> np.ndarray:
    t.expect("dim1")
    n = t.integer(f"{what} dim1")
    if n < 0:
        raise ValueError(f"{t.source}: {what} has negative size {n}")
    out = np.empty(n)
    for i in range(n):
        t.expect("val")
        idx = t.integer(f"{what} entry index")
        if idx != i:
            raise ValueError(f"{t.source}: {what} entry index {idx}, expected {i}")
        out[i] = t.number(f"{what}[{i}]")
    t.expect("end")
    return out


def parse_ngnet(text: str, source: str = "<string>") -> NGnetUnits:
    """Parse the text of an NGnet file; raises ValueError with the source and the problem."""
    t = _Tokens(text, source)
    mus, invs, wts, sig2s = [], [], [], []
    while True:
        tok = t.next("'TGaussianUnit' or 'end'")
        if tok == "end":
            break
        if tok != "TGaussianUnit":
            raise ValueError(f"{source}: expected 'TGaussianUnit' or 'end', got {tok!r}")
        index = t.integer("unit index")
        if index != len(mus):
            raise ValueError(f"{source}: unit index {index}, expected {len(mus)}")
        items: dict = {}
        while True:
            key = t.next("an item or 'end'")
            if key == "end":
                break
            what = f"unit {index} {key}"
            if key in items:
                raise ValueError(f"{source}: {what} given twice")
            if key in ("Wt", "invSigma"):
                items[key] = _read_matrix(t, what)
            elif key == "mu":
                items[key] = _read_vector(t, what)
            elif key == "sig2":
                items[key] = t.number(what)
            else:
                raise ValueError(f"{source}: unknown item {key!r} in unit {index}")
        for req in ("mu", "invSigma"):
            if req not in items:
                raise ValueError(f"{source}: unit {index} has no {req!r}")
        d = items["mu"].shape[0]
        if items["invSigma"].shape != (d, d):
            raise ValueError(f"{source}: unit {index} invSigma is {items['invSigma'].shape}, "
                             f"expected {(d, d)} to match mu")
        if mus and d != mus[0].shape[0]:
            raise ValueError(f"{source}: unit {index} has dimension {d}, unit 0 has {mus[0].shape[0]}")
        mus.append(items["mu"])
        invs.append(items["invSigma"])
        wts.append(items.get("Wt"))
        sig2s.append(items.get("sig2"))
    if not mus:
        raise ValueError(f"{source}: no units")
    wt = None
    if all(w is not None for w in wts):
        if len({w.shape for w in wts}) != 1:
            raise ValueError(f"{source}: Wt shapes differ between units")
        wt = np.stack(wts)
    sig2 = np.array(sig2s, dtype=np.float64) if all(s is not None for s in sig2s) else None
    return NGnetUnits(np.stack(mus), np.stack(invs), wt, sig2)


def load_ngnet(path: str | os.PathLike, *, dim: int | None = None) -> NGnetUnits:
    """Read an NGnet file; with ``dim`` given, a file of another state dimension is an error.

    Every problem is a ValueError naming the file: missing, a folder, unreadable, not ASCII text
    (e.g. an .npz given by mistake), or not in the grammar above.
    """
    path = os.fspath(path)
    try:
        with open(path, "r", encoding="ascii") as f:
            text = f.read()
    except IsADirectoryError:
        raise ValueError(f"bf_file: {path} is a folder, not an NGnet .dat file") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"bf_file: {path} is not an NGnet .dat file (not ASCII text: byte "
                         f"{e.object[e.start]:#04x} at offset {e.start})") from None
    except OSError as e:
        raise ValueError(f"bf_file: cannot read {path} ({e.strerror or e})") from None
    units = parse_ngnet(text, source=path)
    if dim is not None and units.mu.shape[1] != dim:
        raise ValueError(f"bf_file: {path} has units of dimension {units.mu.shape[1]}; "
                         f"this task needs dimension {dim}")
    return units


def _fmt(v: float) -> str:
    return f"{float(v):.17g}"


def _matrix_lines(name: str, m: np.ndarray, pad: str) -> Iterator[str]:
    yield f"{pad}{name}"
    yield f"{pad}  rows {m.shape[0]}"
    yield f"{pad}  cols {m.shape[1]}"
    for i, row in enumerate(m):
        yield f"{pad}  row {i} " + " ".join(_fmt(v) for v in row)
    yield f"{pad}end"


def _lines(units: NGnetUnits) -> Iterator[str]:
    # Layout of the reference file: two spaces per nesting level, one item token per line.
    for k in range(units.num_units):
        yield f"  TGaussianUnit {k}"
        if units.wt is not None:
            yield from _matrix_lines("Wt", units.wt[k], "    ")
        m = units.mu[k]
        yield "    mu"
        yield f"      dim1 {m.shape[0]}"
        for i, v in enumerate(m):
            yield f"      val {i} {_fmt(v)}"
        yield "    end"
        yield from _matrix_lines("invSigma", units.inv_sigma[k], "    ")
        if units.sig2 is not None:
            yield f"    sig2 {_fmt(units.sig2[k])}"
        yield "  end"
    yield "end"


def format_ngnet(units: NGnetUnits) -> str:
    return "\n".join(_lines(units)) + "\n"


def save_ngnet(path: str | os.PathLike, units: NGnetUnits) -> None:
    """Write an NGnet file in the original format (17 significant digits)."""
    with open(os.fspath(path), "w", encoding="ascii") as f:
        f.write(format_ngnet(units))


def file_sha256(path: str | os.PathLike) -> str:
    """The SHA-256 of a file's bytes (hex): a basis set's identity in a run's metadata, whatever
    its path."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
