"""Airframes: which vehicle a run flies, and the JSBSim instance that flies it.

An airframe is named on every command line (``--airframe NAME|FILE``, ``INTERFACES.md``
"Airframes"):

* ``thesis`` -- the thesis's linear lateral model (``config/default.toml`` ``[model]``);
* ``aerosonde`` -- the Aerosonde JSBSim aircraft file of this project,
  ``config/airframes/aerosonde/aerosonde.xml`` (Beard & McLain's parameters);
* ``jsbsim:MODEL`` -- any aircraft of JSBSim's own data (``jsbsim.get_default_root_dir()``),
  e.g. ``jsbsim:c172p``;
* ``FILE.toml`` -- a user's airframe file: ``[airframe]`` with ``jsbsim = "PATH.xml"`` (a JSBSim
  aircraft file, relative to the TOML file) or ``jsbsim = "MODEL"``, and optionally
  ``airspeed_m_s`` and ``altitude_m``; or a ``[model]`` table (a linear airframe like ``thesis``,
  laid over the configuration by its reader).

:func:`resolve` turns a name into an :class:`Airframe`; :func:`load_fdm` builds a JSBSim
``FGFDMExec`` flying it, optionally with every aerodynamic coefficient dispersed
(:class:`Dispersion`); :class:`SurfaceMap` converts surface deflections in rad to JSBSim's
normalised commands. JSBSim's own console output is silenced (its errors still raise).
"""
from __future__ import annotations

import math
import shutil
import tempfile
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from config.errors import FtcError

__all__ = ["AirframeError", "Airframe", "Dispersion", "SurfaceMap", "resolve", "load_fdm",
           "command_limits_rad", "travel_from_trim_rad", "linear_airframe_config",
           "airframes_dir", "jsbsim_root", "CRUISE_CL", "DEFAULT_ALTITUDE_M"]

FT = 0.3048                    # m per ft
LBF = 4.4482216152605          # N per lbf
SLUG_FT2 = 1.3558179483314     # kg m^2 per slug ft^2

CRUISE_CL = 0.4                # lift coefficient that sets the default cruise of jsbsim: aircraft
DEFAULT_ALTITUDE_M = 100.0     # default trim altitude above the (flat, sea-level) terrain, m
AEROSONDE_CRUISE_M_S = 25.0    # Beard & McLain's trim airspeed of the Aerosonde (Va0), m/s
_DISPERSION_STREAM = 0xD15     # SeedSequence key of the dispersion draws (independent stream)


class AirframeError(FtcError, ValueError):
    """An airframe that cannot be flown; the message is one line naming the airframe and cause."""


def airframes_dir() -> Path:
    """The packaged airframes folder (``config/airframes``), holding ``aerosonde/aerosonde.xml``."""
    import config
    return Path(config.__file__).resolve().parent / "airframes"


def jsbsim_root() -> Path:
    """JSBSim's own data folder (aircraft/, engine/, systems/) of the installed jsbsim package."""
    import jsbsim
    return Path(jsbsim.get_default_root_dir())


@dataclass(frozen=True)
class Airframe:
    """A resolved airframe.

    ``kind`` is ``"linear"`` (``thesis`` or a TOML ``[model]``) or ``"jsbsim"``. For JSBSim
    airframes ``xml`` is the aircraft file and ``model`` its name (the file's stem);
    ``cruise_airspeed_m_s`` is the default trim airspeed (None: from ``CRUISE_CL``, see
    :meth:`default_airspeed_m_s`) and ``altitude_m`` the default trim altitude, m above the
    terrain (at sea level).
    """
    name: str
    kind: str
    model: str = ""
    xml: Path | None = None
    cruise_airspeed_m_s: float | None = None
    altitude_m: float = DEFAULT_ALTITUDE_M
    toml: Path | None = None

    @property
    def is_jsbsim(self) -> bool:
        return self.kind == "jsbsim"

    def default_airspeed_m_s(self, fdm=None) -> float:
        """The cruise airspeed, m/s: the airframe's own, else the speed at which level flight
        needs C_L = ``CRUISE_CL`` (a typical cruise lift coefficient) at the trim altitude,
        V = sqrt(2 W / (rho S C_L)), from the weight W and wing area S JSBSim loaded (``fdm``, an
        FGFDMExec of this airframe; one is built when None)."""
        if self.cruise_airspeed_m_s is not None:
            return float(self.cruise_airspeed_m_s)
        if fdm is None:
            fdm, _ = load_fdm(self, 1.0 / 120.0)
        fdm["ic/h-sl-ft"] = self.altitude_m / FT
        fdm["ic/vt-fps"] = 100.0
        fdm.run_ic()
        w_lbf = fdm["inertia/weight-lbs"]
        s_ft2 = fdm["metrics/Sw-sqft"]
        rho = fdm["atmosphere/rho-slugs_ft3"]
        if not (w_lbf > 0 and s_ft2 > 0 and rho > 0):
            raise AirframeError(f"airframe {self.name}: no default airspeed (weight {w_lbf} lbf, "
                                f"wing area {s_ft2} ft^2); give --airspeed")
        v_fps = math.sqrt(2.0 * w_lbf / (rho * s_ft2 * CRUISE_CL))
        return round(v_fps * FT, 1)


def resolve(name: str) -> Airframe:
    """The airframe named ``name`` (``thesis`` | ``aerosonde`` | ``jsbsim:MODEL`` | ``FILE.toml``);
    AirframeError (one line) when it does not exist."""
    name = str(name).strip()
    if name == "thesis":
        return Airframe(name="thesis", kind="linear")
    if name == "aerosonde":
        xml = airframes_dir() / "aerosonde" / "aerosonde.xml"
        if not xml.is_file():
            raise AirframeError(f"airframe aerosonde: aircraft file {xml} is missing "
                                "(package data not installed?)")
        return Airframe(name="aerosonde", kind="jsbsim", model="aerosonde", xml=xml,
                        cruise_airspeed_m_s=AEROSONDE_CRUISE_M_S)
    if name.startswith("jsbsim:"):
        model = name.split(":", 1)[1]
        xml = _jsbsim_model_xml(model, name)
        return Airframe(name=name, kind="jsbsim", model=model, xml=xml)
    if name.endswith(".toml"):
        return _from_toml(Path(name))
    raise AirframeError(f"airframe {name!r}: unknown; expected thesis, aerosonde, jsbsim:MODEL "
                        "or FILE.toml")


def _jsbsim_model_xml(model: str, name: str) -> Path:
    if not model or "/" in model or "\\" in model or model.startswith("."):
        raise AirframeError(f"airframe {name!r}: MODEL must be the name of an aircraft of "
                            "JSBSim's data (e.g. jsbsim:c172p)")
    xml = jsbsim_root() / "aircraft" / model / f"{model}.xml"
    if not xml.is_file():
        raise AirframeError(f"airframe {name}: JSBSim has no aircraft {model!r} "
                            f"(no {xml})")
    return xml


def _from_toml(path: Path) -> Airframe:
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise AirframeError(f"airframe {path}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise AirframeError(f"airframe {path}: not TOML: {exc}") from None
    af = data.get("airframe", {})
    if not isinstance(af, dict):
        raise AirframeError(f"airframe {path}: [airframe] must be a table")
    unknown = set(af) - {"jsbsim", "airspeed_m_s", "altitude_m"}
    if unknown:
        raise AirframeError(f"airframe {path}: unknown key airframe.{sorted(unknown)[0]}")
    if "jsbsim" not in af:
        if "model" in data:
            return Airframe(name=str(path), kind="linear", toml=path)
        raise AirframeError(f"airframe {path}: needs airframe.jsbsim (an aircraft file or "
                            "JSBSim model name) or a [model] table")
    ref = str(af["jsbsim"])
    if ref.endswith(".xml"):
        xml = (path.parent / ref).resolve()
        if not xml.is_file():
            raise AirframeError(f"airframe {path}: airframe.jsbsim: no file {xml}")
        model = xml.stem
    else:
        model = ref
        xml = _jsbsim_model_xml(model, str(path))
    try:
        speed = None if "airspeed_m_s" not in af else float(af["airspeed_m_s"])
        alt = float(af.get("altitude_m", DEFAULT_ALTITUDE_M))
    except (TypeError, ValueError):
        raise AirframeError(f"airframe {path}: airframe.airspeed_m_s and airframe.altitude_m "
                            "must be numbers") from None
    if speed is not None and not speed > 0:
        raise AirframeError(f"airframe {path}: airframe.airspeed_m_s must be > 0")
    if not alt > 0:
        raise AirframeError(f"airframe {path}: airframe.altitude_m must be > 0")
    return Airframe(name=str(path), kind="jsbsim", model=model, xml=xml,
                    cruise_airspeed_m_s=speed, altitude_m=alt, toml=path)


# ------------------------------------------------------------------------------ dispersion
@dataclass(frozen=True)
class Dispersion:
    """Every aerodynamic coefficient scaled by 1 + U(-frac, frac), drawn from ``seed``.

    "Coefficient" = each ``<function>`` of an ``<axis>`` of the aircraft's ``<aerodynamics>``
    (JSBSim sums them into that axis's force or moment); helper functions outside the axes are not
    scaled. One factor per coefficient, drawn in document order from a
    ``numpy.random.SeedSequence([seed, 0xD15])`` stream (independent of every other stream of
    the seed).
    """
    frac: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not (0.0 <= self.frac < 1.0):
            raise AirframeError(f"dispersion {self.frac}: must be in [0, 1)")

    @property
    def active(self) -> bool:
        return self.frac > 0.0


def _aero_element(root: ET.Element,
                  xml: Path) -> tuple[ET.Element, ET.ElementTree[ET.Element] | None, Path]:
    """The <aerodynamics> element, possibly from its own file (``file=`` attribute)."""
    aero = root.find("aerodynamics")
    if aero is None:
        raise AirframeError(f"aircraft file {xml}: no <aerodynamics>")
    ref = aero.get("file")
    if not ref:
        return aero, None, xml
    for cand in (xml.parent / ref, xml.parent / f"{ref}.xml"):
        if cand.is_file():
            tree = ET.parse(cand)
            return tree.getroot(), tree, cand
    raise AirframeError(f"aircraft file {xml}: aerodynamics file {ref!r} not found")


def disperse_xml(xml_src: Path, out_dir: Path, disp: Dispersion) -> dict[str, float]:
    """Copy the aircraft folder of ``xml_src`` into ``out_dir`` with every axis function's value
    multiplied by its factor (a ``<value>`` inserted into a top-level ``<product>``, or the
    function's operation wrapped in one). Returns {coefficient name: factor}."""
    src_dir = xml_src.parent
    dst_dir = out_dir / src_dir.name
    shutil.copytree(src_dir, dst_dir)
    dst_xml = dst_dir / xml_src.name
    tree = ET.parse(dst_xml)
    aero, aero_tree, aero_path = _aero_element(tree.getroot(), dst_xml)
    rng = np.random.default_rng(np.random.SeedSequence([int(disp.seed), _DISPERSION_STREAM]))
    factors: dict[str, float] = {}
    for i, axis in enumerate(aero.iter("axis")):
        for j, fn in enumerate(axis.findall("function")):
            k = float(1.0 + rng.uniform(-disp.frac, disp.frac))
            name = fn.get("name") or f"axis{i}/function{j}"
            factors[name] = k
            ops = [c for c in fn if c.tag != "description"]
            if not ops:
                continue
            val = ET.Element("value")
            val.text = repr(k)
            if len(ops) == 1 and ops[0].tag == "product":
                ops[0].insert(0, val)
            else:
                prod = ET.Element("product")
                prod.append(val)
                for c in ops:
                    fn.remove(c)
                    prod.append(c)
                fn.append(prod)
    (aero_tree or tree).write(aero_path if aero_tree is not None else dst_xml,
                              encoding="utf-8", xml_declaration=True)
    if aero_tree is not None:
        tree.write(dst_xml, encoding="utf-8", xml_declaration=True)
    return factors


# ------------------------------------------------------------------------------ loading
def _quiet_jsbsim() -> None:
    import jsbsim
    jsbsim.FGJSBBase().debug_lvl = 0


def load_fdm(af: Airframe, dt_s: float, dispersion: Dispersion | None = None):
    """``(fdm, factors)``: a JSBSim FGFDMExec flying ``af`` at physics step ``dt_s`` (s), output
    disabled, not yet initialised (set ``ic/...`` and call ``run_ic``), and the dispersion
    factors {coefficient: factor} it was built with (empty when not dispersed). With an active
    ``dispersion`` the aircraft is loaded from a dispersed copy (:func:`disperse_xml`) in a
    temporary folder, removed once loaded."""
    import jsbsim
    if not af.is_jsbsim or af.xml is None:
        raise AirframeError(f"airframe {af.name}: not a JSBSim airframe")
    if not dt_s > 0:
        raise AirframeError(f"airframe {af.name}: physics step must be > 0 s, got {dt_s}")
    _quiet_jsbsim()
    root = jsbsim_root()
    factors: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="ftc-airframe-") as tmp:
        xml = af.xml
        if dispersion is not None and dispersion.active:
            factors = disperse_xml(xml, Path(tmp), dispersion)
            xml = Path(tmp) / xml.parent.name / xml.name
        fdm = jsbsim.FGFDMExec(str(root))
        fdm.set_debug_level(0)
        fdm.disable_output()
        try:
            ok = fdm.load_model_with_paths(xml.stem, str(xml.parent), str(root / "engine"),
                                           str(root / "systems"), False)
        except jsbsim.BaseError as exc:
            msg = " ".join(str(exc).split())
            raise AirframeError(f"airframe {af.name}: JSBSim cannot load {af.xml}: {msg}") from None
        if not ok:
            raise AirframeError(f"airframe {af.name}: JSBSim cannot load {af.xml}")
    fdm.set_dt(float(dt_s))
    return fdm, factors


# ------------------------------------------------------------------------------ surfaces
@dataclass(frozen=True)
class SurfaceMap:
    """Deflection (rad) <-> JSBSim normalised command of one surface, measured on the loaded FCS.

    ``cmd`` is the command property (e.g. ``fcs/aileron-cmd-norm``), ``pos`` the deflection
    property JSBSim's aerodynamics read (``fcs/left-aileron-pos-rad``, ``fcs/rudder-pos-rad``,
    ``fcs/elevator-pos-rad``). ``gain_pos`` / ``gain_neg`` are rad per unit command for positive /
    negative commands (FCS ranges may be asymmetric, e.g. the c172p aileron +15/-20 deg), and
    ``max_pos_rad`` / ``max_neg_rad`` the deflections at command +1 / -1.
    """
    cmd: str
    pos: str
    gain_pos: float
    gain_neg: float
    max_pos_rad: float
    max_neg_rad: float

    def to_norm(self, rad: float) -> float:
        """Command for a deflection of ``rad`` (clipped to [-1, 1] by JSBSim's FCS)."""
        return rad / self.gain_pos if rad >= 0.0 else rad / self.gain_neg

    def to_rad(self, norm: float) -> float:
        return norm * self.gain_pos if norm >= 0.0 else norm * self.gain_neg

    @classmethod
    def measure(cls, fdm, cmd: str, pos: str, airframe: str, probe: float = 0.1) -> SurfaceMap:
        """Measure the map by commanding +/- ``probe`` and +/- 1 and reading ``pos`` after an
        initialisation run (the FCS evaluated at dt = 0). Leaves the command at 0."""
        vals = {}
        for c in (probe, -probe, 1.0, -1.0):
            fdm[cmd] = c
            fdm.run_ic()
            vals[c] = fdm[pos]
        fdm[cmd] = 0.0
        fdm.run_ic()
        gp, gn = vals[probe] / probe, vals[-probe] / -probe
        if not (gp > 1e-6 and gn > 1e-6):
            raise AirframeError(f"airframe {airframe}: {pos} does not follow {cmd} "
                                f"(+{probe:g} -> {vals[probe]:.4g} rad, -{probe:g} -> "
                                f"{vals[-probe]:.4g} rad): cannot map rad to commands")
        return cls(cmd, pos, gp, gn, vals[1.0], vals[-1.0])


# ------------------------------------------------------------------------------ command limits
def travel_from_trim_rad(maps: dict, aileron_trim_rad: float, rudder_trim_rad: float
                         ) -> tuple[float, float]:
    """(aileron, rudder) deflection available from the trim deflections both ways (rad): the
    smaller of the FCS travel above and below trim, per surface (``maps`` from
    ``aerosonde.trim.surface_maps``)."""
    am, rm = maps["aileron"], maps["rudder"]
    return (float(min(am.max_pos_rad - aileron_trim_rad, aileron_trim_rad - am.max_neg_rad)),
            float(min(rm.max_pos_rad - rudder_trim_rad, rudder_trim_rad - rm.max_neg_rad)))


def command_limits_rad(airframe: Airframe | str, configured, *, trim=None, maps=None,
                       airspeed_m_s: float | None = None) -> tuple[float, float]:
    """The deflection limits (aileron, rudder) in rad that ``controls[0]`` / ``controls[2]`` = +/-1
    stand for (INTERFACES.md "Commands"), the same on both ends of the link:

    * linear airframes (``thesis``, a TOML ``[model]``): ``configured`` (``[actuators]
      limit_rad``);
    * JSBSim airframes: per surface min(configured, travel from trim), the travel
      (:func:`travel_from_trim_rad`) measured on the aircraft's own FCS at the level trim of the
      *nominal* aircraft (undispersed: the service is never told the dispersion) at
      ``airspeed_m_s`` (None: its cruise), i.e. ``JSBSimPlant.surface_limits_rad`` of the
      undispersed plant. ``trim`` (an ``aerosonde.trim.TrimPoint``) and ``maps`` of that nominal
      aircraft may be given when the caller has them (e.g. from ``linearise``); else they are
      computed (a load and a trim, ~1 s).

    Raises :class:`AirframeError` when the airframe does not load or trim.
    """
    af = resolve(airframe) if isinstance(airframe, str) else airframe
    conf = tuple(float(v) for v in configured)
    if not af.is_jsbsim:
        return conf[0], conf[1]
    if trim is None or maps is None:
        from .trim import surface_maps
        from .trim import trim as trim_fn
        fdm, _ = load_fdm(af, 1.0 / 120.0)
        maps = surface_maps(fdm, af.name)
        trim = trim_fn(af, airspeed_m_s, None, fdm=fdm, maps=maps)
    travel = travel_from_trim_rad(maps, trim.aileron_rad, trim.rudder_rad)
    return min(conf[0], travel[0]), min(conf[1], travel[1])


def linear_airframe_config(cfg, af: Airframe | str):
    """``cfg`` flying the linear airframe ``af``: unchanged for ``thesis``, its ``[model]`` laid
    over the configuration's for a TOML file with a ``[model]`` table (validated as
    ``config.load`` validates one)."""
    af = resolve(af) if isinstance(af, str) else af
    if af.is_jsbsim:
        raise AirframeError(f"airframe {af.name}: not a linear airframe")
    if af.toml is None:
        return cfg
    import dataclasses

    import config
    data = tomllib.loads(af.toml.read_text())
    try:
        model = config.load_dict({"model": data["model"]}, source=str(af.toml)).model
    except config.ConfigError as exc:
        raise AirframeError(f"airframe {af.toml}: {exc}") from None
    return dataclasses.replace(cfg, model=model)
