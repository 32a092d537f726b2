"""Build the project's FMUs from their C sources, and check any FMU.

``build()`` compiles each FMU with the system C compiler (``$CC``, default ``gcc``) against the FMI 2.0 / 3.0
headers that ship inside the installed FMPy package, writes its ``modelDescription.xml`` from the model's
variable table (``fmus/auv/auv_variables.h``, the one source of the variables) and zips both into
``<name>.fmu``. Built FMUs are outputs, never committed: they go to ``$VMS_HIL_FMU_DIR`` if set, else to the
user cache directory (``platformdirs.user_cache_dir("vms-hil")/fmus``, e.g. ``~/.cache/vms-hil/fmus``).

``check(path)`` validates any FMU with FMPy's validation and lists its variables (``hil fmu check PATH``).
"""

from __future__ import annotations

import hashlib
import os
import platform
import re
import shutil
import subprocess
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import platformdirs

from hil.errors import BadInputError

FMU_DIR_ENV = "VMS_HIL_FMU_DIR"
_SOURCE_DIR = Path(__file__).parent
_VERSION = "0.1.0"


@dataclass(frozen=True)
class FmuSource:
    """One FMU built from C sources: which files, which FMI version, which variable table."""

    name: str  # model identifier = shared library name = .fmu file stem
    fmi_version: str  # "2.0" or "3.0"
    sources: tuple[str, ...]  # paths relative to fmus/
    variables_header: str
    model_name: str
    description: str


_AUV_DESCRIPTION = (
    "6-DOF AUV dynamics, paper eq. (13) (Fossen 2011), NED/FRD, quaternion attitude, RK4 sub-steps; "
    "defaults RexROV (SF 30k)"
)
FMUS: dict[str, FmuSource] = {
    s.name: s
    for s in (
        FmuSource(
            "auv_fmi2",
            "2.0",
            ("auv/auv_model.c", "auv/fmi_common.c", "auv/fmi2_cs.c"),
            "auv/auv_variables.h",
            "auv",
            _AUV_DESCRIPTION,
        ),
        FmuSource(
            "auv_fmi3",
            "3.0",
            ("auv/auv_model.c", "auv/fmi_common.c", "auv/fmi3_cs.c"),
            "auv/auv_variables.h",
            "auv",
            _AUV_DESCRIPTION,
        ),
    )
}

# Units used by the variable tables, with their SI base-unit exponents (FMI <BaseUnit>).
UNITS: dict[str, dict[str, int]] = {
    "1": {},
    "s": {"s": 1},
    "m": {"m": 1},
    "m3": {"m": 3},
    "kg": {"kg": 1},
    "kg.m": {"kg": 1, "m": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "kg/m3": {"kg": 1, "m": -3},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N.m.s": {"kg": 1, "m": 2, "s": -1},
    "N.s2/m2": {"kg": 1, "m": -1},
    "N.m.s2": {"kg": 1, "m": 2},
}


@dataclass(frozen=True)
class Variable:
    """One row of a C variable table."""

    name: str
    value_reference: int
    causality: str  # independent | parameter | input | output
    variability: str  # fixed | tunable | continuous
    unit: str
    start: float
    description: str


_ROW = re.compile(
    r"^\s*X\(\s*(\w+)\s*,\s*(\d+)\s*,\s*(INDEPENDENT|PARAMETER|INPUT|OUTPUT)\s*,"
    r"\s*(FIXED|TUNABLE|CONTINUOUS)\s*,"
    r'\s*"([^"]*)"\s*,\s*([-+0-9.eE]+)\s*,\s*"([^"]*)"\s*\)'
)
_TOKEN = re.compile(r'#define\s+AUV_INSTANTIATION_TOKEN\s+"([^"]+)"')


def read_variables(header: Path) -> tuple[str, list[Variable]]:
    """The instantiation token and the variables of a C variable table (one ``X(...)`` row per line)."""
    text = header.read_text()
    token = _TOKEN.search(text)
    if token is None:
        raise ValueError(f"{header.name}: no AUV_INSTANTIATION_TOKEN")
    variables = []
    for line in text.splitlines():
        m = _ROW.match(line)
        if m:
            name, vr, causality, variability, unit, start, description = m.groups()
            variables.append(
                Variable(
                    name, int(vr), causality.lower(), variability.lower(), unit, float(start), description
                )
            )
    if not variables:
        raise ValueError(f"{header.name}: no X(...) rows")
    unknown_units = sorted({v.unit for v in variables} - UNITS.keys())
    if unknown_units:
        raise ValueError(f"{header.name}: units without a definition in fmus.build.UNITS: {unknown_units}")
    return token.group(1), variables


def _unit_definitions(variables: list[Variable]) -> str:
    rows = []
    for unit in sorted({v.unit for v in variables}):
        exponents = " ".join(f'{k}="{e}"' for k, e in UNITS[unit].items())
        rows.append(f'    <Unit name="{unit}"><BaseUnit {exponents}/></Unit>')
    return "  <UnitDefinitions>\n" + "\n".join(rows) + "\n  </UnitDefinitions>\n"


def _header(source: FmuSource, token_attr: str, token: str, digest: str) -> str:
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<fmiModelDescription fmiVersion="{source.fmi_version}" modelName="{source.model_name}" '
        f'{token_attr}="{token}" description={quoteattr(source.description)} '
        f'generationTool="vms-hil fmus.build" version="{_VERSION}+{digest}" '
        'variableNamingConvention="flat">\n'
    )


_EXPERIMENT = '  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.030303030303030304"/>\n'


def _variable_attributes(v: Variable) -> str:
    """The attributes FMI 2.0's ScalarVariable and FMI 3.0's Float64 share; outputs are calculated."""
    initial = ' initial="calculated"' if v.causality == "output" else ""
    return (
        f'name="{v.name}" valueReference="{v.value_reference}" causality="{v.causality}" '
        f'variability="{v.variability}"{initial}'
    )


def _start_attribute(v: Variable) -> str:
    """A start value for parameters and inputs (FMI forbids one on calculated outputs and on the time)."""
    return "" if v.causality in ("output", "independent") else f' start="{v.start!r}"'


def model_description_fmi2(source: FmuSource, token: str, variables: list[Variable], digest: str) -> str:
    """modelDescription.xml (FMI 2.0, co-simulation) of a variable table."""
    xml = _header(source, "guid", token, digest)
    xml += (
        f'  <CoSimulation modelIdentifier="{source.name}" canHandleVariableCommunicationStepSize="true" '
        'canGetAndSetFMUstate="true" canSerializeFMUstate="true" '
        'canNotUseMemoryManagementFunctions="true"/>\n'
    )
    scalar = [v for v in variables if v.causality != "independent"]  # FMI 2.0 has no time variable
    xml += _unit_definitions(scalar) + _EXPERIMENT + "  <ModelVariables>\n"
    for v in scalar:
        xml += (
            f"    <ScalarVariable {_variable_attributes(v)} description={quoteattr(v.description)}>"
            f'<Real{_start_attribute(v)} unit="{v.unit}"/></ScalarVariable>\n'
        )
    xml += "  </ModelVariables>\n  <ModelStructure>\n    <Outputs>\n"
    indices = [i + 1 for i, v in enumerate(scalar) if v.causality == "output"]
    # outputs are states: no direct feed-through from any input within a step
    xml += "".join(f'      <Unknown index="{i}" dependencies=""/>\n' for i in indices)
    xml += "    </Outputs>\n    <InitialUnknowns>\n"
    xml += "".join(f'      <Unknown index="{i}"/>\n' for i in indices)
    xml += "    </InitialUnknowns>\n  </ModelStructure>\n</fmiModelDescription>\n"
    return xml


def model_description_fmi3(source: FmuSource, token: str, variables: list[Variable], digest: str) -> str:
    """modelDescription.xml (FMI 3.0, co-simulation) of a variable table."""
    xml = _header(source, "instantiationToken", token, digest)
    xml += (
        f'  <CoSimulation modelIdentifier="{source.name}" canHandleVariableCommunicationStepSize="true" '
        'canGetAndSetFMUState="true" canSerializeFMUState="true" hasEventMode="false" '
        'providesIntermediateUpdate="false" canReturnEarlyAfterIntermediateUpdate="false"/>\n'
    )
    xml += _unit_definitions(variables) + _EXPERIMENT + "  <ModelVariables>\n"
    for v in variables:
        xml += (
            f'    <Float64 {_variable_attributes(v)}{_start_attribute(v)} unit="{v.unit}" '
            f"description={quoteattr(v.description)}/>\n"
        )
    xml += "  </ModelVariables>\n  <ModelStructure>\n"
    outputs = [v.value_reference for v in variables if v.causality == "output"]
    xml += "".join(f'    <Output valueReference="{vr}" dependencies=""/>\n' for vr in outputs)
    xml += "".join(f'    <InitialUnknown valueReference="{vr}"/>\n' for vr in outputs)
    xml += "  </ModelStructure>\n</fmiModelDescription>\n"
    return xml


def default_output_dir() -> Path:
    """Where built FMUs go: ``$VMS_HIL_FMU_DIR``, else the user cache dir's ``fmus`` folder."""
    override = os.environ.get(FMU_DIR_ENV)
    return Path(override) if override else Path(platformdirs.user_cache_dir("vms-hil")) / "fmus"


def fmi_headers_dir() -> Path:
    """The FMI 2.0 / 3.0 C headers shipped inside the installed FMPy package."""
    import fmpy

    headers = Path(fmpy.__file__).parent / "c-code"
    if not (headers / "fmi2Functions.h").is_file() or not (headers / "fmi3Functions.h").is_file():
        raise BadInputError(f"the installed FMPy has no FMI headers in {headers}; reinstall fmpy")
    return headers


def _binary_dir(fmi_version: str) -> str:
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        raise BadInputError(
            "building FMUs is supported on x86_64 Linux only "
            f"(this is {platform.system()} {platform.machine()})"
        )
    return "linux64" if fmi_version == "2.0" else "x86_64-linux"


def _compiler() -> str:
    cc = os.environ.get("CC", "gcc")
    path = shutil.which(cc)
    if path is None:
        raise BadInputError(
            f"no C compiler found: '{cc}' is not on PATH. Building FMUs needs gcc "
            "(e.g. `apt-get install gcc`), or set CC to another C compiler."
        )
    return path


def source_digest(source: FmuSource) -> str:
    """A digest of everything an FMU is built from (sources, the headers beside them, the variable table, this
    builder): detects stale builds."""
    h = hashlib.sha256()
    sources = [_SOURCE_DIR / rel for rel in source.sources]
    headers = {p for s in sources for p in s.parent.glob("*.h")} | {_SOURCE_DIR / source.variables_header}
    for path in (*sources, *sorted(headers)):
        h.update(path.read_bytes())
    h.update(Path(__file__).read_bytes())
    return h.hexdigest()[:12]


def _build_one(source: FmuSource, out_dir: Path, cc: str) -> Path:
    token, variables = read_variables(_SOURCE_DIR / source.variables_header)
    digest = source_digest(source)
    writer = model_description_fmi2 if source.fmi_version == "2.0" else model_description_fmi3
    xml = writer(source, token, variables, digest)
    binary_dir = _binary_dir(source.fmi_version)
    with tempfile.TemporaryDirectory(prefix=f"{source.name}-") as tmp:
        library = Path(tmp) / f"{source.name}.so"
        cmd = [
            # the FMI API fixes every function's parameters; the unsupported functions ignore theirs
            cc, "-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra",
            "-Wno-unused-parameter",
            f"-I{fmi_headers_dir()}", f"-I{_SOURCE_DIR / 'auv'}",
            *(str(_SOURCE_DIR / s) for s in source.sources), "-o", str(library), "-lm",
        ]  # fmt: skip
        result = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if result.returncode != 0:
            raise BadInputError(f"compiling {source.name} failed:\n{result.stderr.strip()}")
        out_dir.mkdir(parents=True, exist_ok=True)
        fmu = out_dir / f"{source.name}.fmu"
        partial = fmu.with_name(f"{fmu.name}.{os.getpid()}.partial")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("modelDescription.xml", xml)
            zf.write(library, f"binaries/{binary_dir}/{source.name}.so")
        partial.replace(fmu)  # atomic: a concurrent reader never sees a half-written FMU
    return fmu


def available() -> list[str]:
    """Names of the FMUs this package builds."""
    return sorted(FMUS)


def build(name: str | None = None, out_dir: Path | None = None) -> list[Path]:
    """Compile and package FMU ``name`` (all of them if None) into ``out_dir``; the paths of the .fmu files.

    Raises BadInputError for an unknown name, a missing C compiler or a failed compilation.
    """
    if name is not None and name not in FMUS:
        raise BadInputError(f"unknown FMU {name!r}; available: {', '.join(available())}")
    cc = _compiler()
    out = Path(out_dir) if out_dir is not None else default_output_dir()
    names = [name] if name is not None else available()
    return [_build_one(FMUS[n], out, cc) for n in names]


def ensure_built(name: str, out_dir: Path | None = None) -> Path:
    """The path of FMU ``name``, built first if it is missing or older than its sources."""
    if name not in FMUS:
        raise BadInputError(f"unknown FMU {name!r}; available: {', '.join(available())}")
    out = Path(out_dir) if out_dir is not None else default_output_dir()
    fmu = out / f"{name}.fmu"
    if fmu.is_file():
        try:
            with zipfile.ZipFile(fmu) as zf:
                xml = zf.read("modelDescription.xml").decode()
            if f'+{source_digest(FMUS[name])}"' in xml:
                return fmu
        except (OSError, KeyError, zipfile.BadZipFile):
            pass
    return build(name, out)[0]


@dataclass
class VariableRow:
    """One line of a check report."""

    name: str
    value_reference: int
    type: str
    causality: str
    variability: str
    unit: str | None
    start: str | None


@dataclass
class FmuReport:
    """What ``check`` found: the FMU's identity, its variables, its validation problems (empty = valid)."""

    path: Path
    fmi_version: str
    model_name: str
    co_simulation: bool
    model_exchange: bool
    platforms: list[str]
    variables: list[VariableRow] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """Whether the check found no problem."""
        return not self.problems

    def __str__(self) -> str:
        interfaces = (("co-simulation", self.co_simulation), ("model exchange", self.model_exchange))
        kinds = " + ".join(k for k, has in interfaces if has) or "no interface"
        lines = [
            f"{self.path.name}: FMI {self.fmi_version}, model {self.model_name!r}, {kinds}, "
            f"binaries: {', '.join(self.platforms) or 'none'}",
            f"validation: {'OK' if self.ok else f'{len(self.problems)} problem(s)'}",
            *(f"  problem: {p}" for p in self.problems),
            f"{len(self.variables)} variables:",
            f"  {'name':<12} {'vr':>4} {'type':<8} {'causality':<11} {'variability':<11} {'unit':<8} start",
        ]
        for v in self.variables:
            lines.append(
                f"  {v.name:<12} {v.value_reference:>4} {v.type:<8} {v.causality:<11} {v.variability:<11} "
                f"{v.unit or '':<8} {v.start if v.start is not None else ''}"
            )
        return "\n".join(lines)


def check(path: Path | str) -> FmuReport:
    """Validate any FMU with FMPy's validation and list its variables (``hil fmu check PATH``).

    Raises BadInputError if the file is missing or is not an FMU at all (no readable modelDescription.xml).
    """
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    path = Path(path)
    if not path.is_file():
        raise BadInputError(f"no such FMU file: {path}")
    try:
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
    except zipfile.BadZipFile as e:
        raise BadInputError(f"{path} is not an FMU (not a zip archive)") from e
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as e:  # fmpy raises plain Exceptions for malformed XML
        raise BadInputError(f"{path}: cannot read modelDescription.xml: {e}") from e
    platforms = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
    report = FmuReport(
        path=path,
        fmi_version=md.fmiVersion,
        model_name=md.modelName,
        co_simulation=md.coSimulation is not None,
        model_exchange=md.modelExchange is not None,
        platforms=platforms,
        problems=list(validate_fmu(str(path))),
    )
    for v in md.modelVariables:
        report.variables.append(
            VariableRow(
                v.name,
                v.valueReference,
                v.type,
                v.causality,
                v.variability,
                v.unit,
                None if v.start is None else str(v.start),
            )  # fmt: skip
        )
    return report
