#!/usr/bin/env python3
"""Run the stock ROS 2 rosidl generators on an interface package, no ROS install needed.

Usage (with the interpreter of the venv made by .ci/venv.sh):

    python tests/python/rosidl_check.py <msg package dir> <output dir>

It does what `colcon build` of the package would do up to (not including) the
compiler, with the same generator arguments files that rosidl_cmake writes:

  idl  rosidl_adapter: .msg -> .idl, then rosidl_parser parses the .idl, the
       types it uses must be messages of the package or of a dependency named
       in rosidl_generate_interfaces(... DEPENDENCIES ...) (or package.xml when
       there is no CMakeLists.txt), and rosidl_generator_type_description
       writes its type description / hash .json (the C/C++ generators need it)
  py   rosidl_generator_py.generate_py, then every generated .py is compiled
       (py_compile) and imported; each message class is default-constructed
  c    rosidl_generator_c.generate_c
  cpp  rosidl_generator_cpp.generate_cpp

Dependencies (builtin_interfaces, std_msgs, ...) are taken from the share/
folders of the ros-* wheels in this interpreter's prefix (or AMENT_PREFIX_PATH).

Prints one line per .msg file of the package, then details of failures and
warnings. Exits 1 if a message fails or any generator output mentions a
(Python) keyword, 2 on a setup error (bad arguments, missing generator or
dependency).
"""

import contextlib
import importlib
import io
import json
import os
import pathlib
import py_compile
import re
import shutil
import sys
import time
import traceback
import types
import xml.etree.ElementTree as ET

STAGES = ('idl', 'py', 'c', 'cpp')
OUTPUT_SUBDIRS = (
    'rosidl_adapter', 'rosidl_generator_type_description', 'rosidl_generator_c',
    'rosidl_generator_cpp', 'rosidl_generator_py', 'arguments', 'pycache')
CMAKE_KEYWORDS = {
    'DEPENDENCIES', 'LIBRARY_NAME', 'SKIP_INSTALL', 'ADD_LINTER_TESTS',
    'SKIP_GROUP_MEMBERSHIP_CHECK'}


class SetupError(Exception):
    pass


# ----------------------------------------------------------------------------
# helpers

def prefixes():
    """Install prefixes to search for share/<package>: this venv first."""
    result = [pathlib.Path(sys.prefix)]
    for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if p and pathlib.Path(p) not in result:
            result.append(pathlib.Path(p))
    return result


def find_share(package):
    for prefix in prefixes():
        share = prefix / 'share' / package
        if (share / 'package.xml').is_file():
            return share
    return None


def short(exc, limit=300):
    text = f'{type(exc).__name__}: {exc}'.strip().replace('\n', ' ')
    return text if len(text) <= limit else text[:limit - 3] + '...'


@contextlib.contextmanager
def captured():
    """Capture what Python code prints (generators print warnings to stderr)."""
    out, err = io.StringIO(), io.StringIO()
    box = {}
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            yield box
        finally:
            box['stdout'], box['stderr'] = out.getvalue(), err.getvalue()


def warning_lines(box):
    lines = [ln for ln in box.get('stderr', '').splitlines() if ln.strip()]
    # stdout is chatter ("Reading input file: ..."), except what looks like a warning
    lines += [ln for ln in box.get('stdout', '').splitlines()
              if re.search(r'(?i)warn|deprecat|keyword|error', ln)]
    return lines


# ----------------------------------------------------------------------------
# the package: package.xml and CMakeLists.txt

def read_package_xml(pkg_dir):
    path = pkg_dir / 'package.xml'
    if not path.is_file():
        raise SetupError(f'{path} not found')
    root = ET.parse(path).getroot()
    name = (root.findtext('name') or '').strip()
    if not name:
        raise SetupError(f'{path}: no <name>')
    deps = []
    for tag in ('depend', 'build_depend'):
        for el in root.findall(tag):
            if el.text and el.text.strip() not in deps:
                deps.append(el.text.strip())
    return name, deps


def read_cmakelists(pkg_dir):
    """(interface files, DEPENDENCIES) of rosidl_generate_interfaces, or None."""
    path = pkg_dir / 'CMakeLists.txt'
    if not path.is_file():
        return None
    text = re.sub(r'#[^\n]*', '', path.read_text(encoding='utf-8'))
    m = re.search(r'rosidl_generate_interfaces\s*\(([^)]*)\)', text)
    if not m:
        return None
    tokens = re.findall(r'"([^"]*)"|(\S+)', m.group(1))
    tokens = [a or b for a, b in tokens]
    files, deps, mode = [], [], 'files'
    for tok in tokens[1:]:  # tokens[0] is the target (${PROJECT_NAME})
        if tok in CMAKE_KEYWORDS:
            mode = 'deps' if tok == 'DEPENDENCIES' else 'other'
        elif mode == 'files':
            files.append(tok)
        elif mode == 'deps':
            deps.append(tok)
    return files, deps


# ----------------------------------------------------------------------------
# dependencies: interface packages and their .idl/.json in share/

def dependency_closure(direct):
    """{package: share dir} for the interface packages direct, recursively."""
    closure = {}
    pending = list(direct)
    while pending:
        pkg = pending.pop(0)
        if pkg in closure:
            continue
        share = find_share(pkg)
        if share is None:
            raise SetupError(
                f"dependency '{pkg}' not found in {', '.join(map(str, prefixes()))} "
                f"(install its wheel, e.g. ros-{pkg.replace('_', '-')})")
        closure[pkg] = share
        for idl in share.glob('*/*.idl'):
            for inc in re.findall(r'#include\s+"([^"/]+)/', idl.read_text(encoding='utf-8')):
                if inc != pkg and inc not in closure:
                    pending.append(inc)
    return closure


def dependency_idls(closure):
    """'pkg:/abs/file.idl' tuples as rosidl_cmake passes ROS_INTERFACE_DEPENDENCIES."""
    result = []
    for pkg, share in closure.items():
        for sub in ('msg', 'srv', 'action'):
            for idl in sorted((share / sub).glob('*.idl')):
                result.append(f'{pkg}:{idl}')
    return result


# ----------------------------------------------------------------------------
# the check

class Check:

    def __init__(self, pkg_dir, out_dir):
        self.pkg_dir = pkg_dir
        self.out = out_dir
        self.status = {}      # msg -> stage -> 'ok' | 'FAIL' | 'skipped'
        self.reasons = {}     # msg -> stage -> [short reasons]
        self.notes = {}       # msg -> [failures not of one stage]
        self.details = []     # (title, text) printed after the table
        self.global_warnings = []
        self.global_failures = []

    # -- bookkeeping
    def fail(self, msg, stage, reason, detail=None):
        self.status[msg][stage] = 'FAIL'
        if stage == 'idl':  # nothing to generate from
            for s in STAGES[1:]:
                self.status[msg][s] = 'skipped'
        self.reasons[msg].setdefault(stage, []).append(reason)
        if detail:
            self.details.append((f'{msg} [{stage}]', detail))

    def ok(self, msg, stage):
        return self.status[msg][stage] == 'ok'

    def alive(self, stage_needed):
        return [m for m in self.order if all(self.ok(m, s) for s in stage_needed)]

    # -- setup
    def setup(self):
        self.pkg_name, xml_deps = read_package_xml(self.pkg_dir)
        cmake = read_cmakelists(self.pkg_dir)
        msg_files = sorted((self.pkg_dir / 'msg').glob('*.msg'))
        if not msg_files:
            raise SetupError(f'no .msg files in {self.pkg_dir / "msg"}')
        self.msgs = [p.stem for p in msg_files]
        for m in self.msgs:
            self.status[m] = {s: 'ok' for s in STAGES}
            self.reasons[m] = {}
            self.notes[m] = []

        if cmake is None:
            listed = [f'msg/{m}.msg' for m in self.msgs]
            direct = xml_deps
            self.dep_source = 'package.xml'
        else:
            listed, direct = cmake
            self.dep_source = 'rosidl_generate_interfaces(... DEPENDENCIES) in CMakeLists.txt'
            for dep in direct:
                if dep not in xml_deps:
                    self.global_failures.append(
                        f"CMakeLists.txt: DEPENDENCIES has '{dep}' but package.xml has no "
                        f'<depend>{dep}</depend>')
        for f in listed:
            if not (self.pkg_dir / f).is_file():
                self.global_failures.append(
                    f"CMakeLists.txt lists '{f}', which does not exist")
            elif not f.endswith('.msg'):
                self.global_warnings.append(f"'{f}' is not a .msg file: not checked")
        listed_norm = {os.path.normpath(f) for f in listed}
        for m in self.msgs:
            if os.path.normpath(f'msg/{m}.msg') not in listed_norm:
                self.notes[m].append('not listed in rosidl_generate_interfaces() of '
                                     'CMakeLists.txt (colcon would not generate it)')

        # only packages with interfaces count (as rosidl_cmake's *_IDL_FILES)
        if cmake is None:
            direct = [d for d in direct
                      if (s := find_share(d)) is not None and any(s.glob('*/*.idl'))]
        self.deps = dependency_closure(direct)
        self.dep_idls = dependency_idls(self.deps)

        self.templates = {}
        for gen in ('rosidl_generator_c', 'rosidl_generator_cpp', 'rosidl_generator_py'):
            share = find_share(gen)
            if share is None or not (share / 'resource').is_dir():
                raise SetupError(f'templates of {gen} not found (share/{gen}/resource)')
            self.templates[gen] = share / 'resource'
        # what rosidl_generator_py_get_typesupports() finds: the ament index
        # resources 'rosidl_typesupport_c' plus rosidl_typesupport_c itself
        impls = set()
        for prefix in prefixes():
            idx = prefix / 'share' / 'ament_index' / 'resource_index' / 'rosidl_typesupport_c'
            if idx.is_dir():
                impls.update(p.name for p in idx.iterdir())
        impls.add('rosidl_typesupport_c')
        self.typesupports = sorted(i for i in impls if find_share(i) is not None)

        for sub in OUTPUT_SUBDIRS:
            shutil.rmtree(self.out / sub, ignore_errors=True)
        self.idl_base = self.out / 'rosidl_adapter' / self.pkg_name
        self.json_dir = self.out / 'rosidl_generator_type_description' / self.pkg_name
        self.args_dir = self.out / 'arguments'
        self.args_dir.mkdir(parents=True, exist_ok=True)

    # -- generator arguments, as rosidl_write_generator_arguments() writes them
    def write_args(self, name, **args):
        path = self.args_dir / f'{name}__arguments.json'
        path.write_text(json.dumps(args, indent=2) + '\n', encoding='utf-8')
        return str(path)

    def idl_tuples(self, msgs):
        return [f'{self.idl_base}:msg/{m}.idl' for m in msgs]

    def target_dependencies(self, msgs):
        return [str(self.idl_base / 'msg' / f'{m}.idl') for m in msgs] + \
            [t.split(':', 1)[1] for t in self.dep_idls]

    def type_description_tuples(self, msgs):
        return [f'msg/{m}.idl:{self.json_dir / "msg" / (m + ".json")}' for m in msgs]

    # -- stage runner: whole package at once (as colcon), per message on error
    def run_stage(self, stage, fn, msgs):
        if not msgs:
            return

        def attempt(subset):
            with captured() as box:
                try:
                    fn(subset)
                    error = None
                except Exception as e:  # noqa: BLE001 - generators raise anything
                    error = (e, traceback.format_exc())
            return error, warning_lines(box)

        error, warns = attempt(msgs)
        if error is not None and len(msgs) > 1:
            # find the culprit(s); msgs are in dependency order
            bad = {}
            for m in msgs:
                err_m, warns_m = attempt([m])
                if err_m is not None:
                    bad[m] = (err_m, warns_m)
            rest = [m for m in msgs if m not in bad]
            for m, (err_m, warns_m) in bad.items():
                self.fail(m, stage, short(err_m[0]),
                          '\n'.join(warns_m + [err_m[1].rstrip()]))
            if not bad:  # fails together only
                for m in msgs:
                    self.fail(m, stage, 'generating the whole package failed: '
                              + short(error[0]), error[1].rstrip())
                return
            error, warns = attempt(rest)  # leave consistent output of the good ones
            if error is not None:
                for m in rest:
                    self.fail(m, stage, short(error[0]), error[1].rstrip())
        elif error is not None:
            self.fail(msgs[0], stage, short(error[0]), '\n'.join(warns + [error[1].rstrip()]))
        self.attribute_warnings(stage, warns, msgs)

    def attribute_warnings(self, stage, warns, msgs):
        for line in warns:
            owners = [m for m in msgs
                      if re.search(rf"""['"]{m}['"]|[/\\]{m}\.(?:idl|msg|json)\b""", line)]
            is_keyword = bool(re.search(r'(?i)keyword', line))
            if not owners:
                self.global_warnings.append(f'[{stage}] {line}')
                if is_keyword:
                    self.global_failures.append(f'[{stage}] warning mentions a keyword: {line}')
                continue
            for m in owners:
                if is_keyword:
                    self.fail(m, stage, f'warning: {line.strip()}')
                else:
                    self.reasons[m].setdefault(stage, []).append(f'warning: {line.strip()}')

    # -- stages
    def stage_idl(self):
        from rosidl_adapter.msg import convert_msg_to_idl
        from rosidl_parser.definition import AbstractNestedType, Message, NamespacedType
        from rosidl_parser.definition import IdlLocator
        from rosidl_parser.parser import parse_idl_file

        local_deps = {}
        for m in self.msgs:
            if not self.ok(m, 'idl'):
                continue
            with captured() as box:
                try:
                    convert_msg_to_idl(self.pkg_dir, self.pkg_name,
                                       pathlib.Path('msg') / f'{m}.msg', self.idl_base / 'msg')
                    idl = parse_idl_file(IdlLocator(self.idl_base, pathlib.Path(f'msg/{m}.idl')))
                    error = None
                except Exception as e:  # noqa: BLE001
                    error = e, traceback.format_exc()
            if error is not None:
                self.fail(m, 'idl', short(error[0]),
                          '\n'.join(warning_lines(box) + [error[1].rstrip()]))
                continue
            self.attribute_warnings('idl', warning_lines(box), [m])
            local_deps[m] = set()
            for message in idl.content.get_elements_of_type(Message):
                for member in message.structure.members:
                    t = member.type
                    if isinstance(t, AbstractNestedType):
                        t = t.value_type
                    if not isinstance(t, NamespacedType):
                        continue
                    pkg, name = str(t.namespaces[0]), str(t.name)
                    ref = f'{pkg}/{name}'
                    if pkg == self.pkg_name:
                        if name not in self.msgs:
                            self.fail(m, 'idl', f"field '{member.name}': {ref} is not a "
                                      'message of this package')
                        else:
                            local_deps[m].add(name)
                    elif pkg not in self.deps:
                        self.fail(m, 'idl', f"field '{member.name}': uses {ref}, but "
                                  f"'{pkg}' is not a dependency ({self.dep_source})")
                    elif not (self.deps[pkg] / t.namespaces[1] / f'{name}.idl').is_file():
                        self.fail(m, 'idl', f"field '{member.name}': {ref} not found in "
                                  f'{self.deps[pkg]}')

        # dependency order (the type description of a message needs its fields' ones)
        self.order, state = [], {}

        def visit(m, chain):
            if state.get(m) == 'done':
                return
            if state.get(m) == 'visiting':
                self.fail(m, 'idl', 'recursive type: ' + ' -> '.join(chain + [m]))
                return
            state[m] = 'visiting'
            for d in sorted(local_deps.get(m, ())):
                visit(d, chain + [m])
                if not self.ok(d, 'idl') and self.ok(m, 'idl'):
                    self.fail(m, 'idl', f'uses {self.pkg_name}/{d}, which failed')
            state[m] = 'done'
            self.order.append(m)

        for m in self.msgs:
            visit(m, [])

        from rosidl_generator_type_description import generate_type_hash

        def type_hash(msgs):
            generate_type_hash(self.write_args(
                'rosidl_generator_type_description',
                package_name=self.pkg_name, output_dir=str(self.json_dir),
                idl_tuples=self.idl_tuples(msgs),
                include_paths=[f'{p}:{s}' for p, s in self.deps.items()]))
        self.run_stage('idl', type_hash, self.alive(['idl']))

    def stage_c(self):
        from rosidl_generator_c import generate_c
        from rosidl_pycommon import convert_camel_case_to_lower_case_underscore as snake

        def gen(msgs):
            generate_c(self.write_args(
                'rosidl_generator_c', package_name=self.pkg_name,
                idl_tuples=self.idl_tuples(msgs), ros_interface_dependencies=self.dep_idls,
                output_dir=str(self.out / 'rosidl_generator_c' / self.pkg_name),
                template_dir=str(self.templates['rosidl_generator_c']),
                target_dependencies=self.target_dependencies(msgs),
                type_description_tuples=self.type_description_tuples(msgs),
                ros_interface_files=[str(self.pkg_dir / 'msg' / f'{m}.msg') for m in msgs]))
        msgs = self.alive(['idl'])
        self.run_stage('c', gen, msgs)
        base = self.out / 'rosidl_generator_c' / self.pkg_name / 'msg'
        self.expect('c', msgs, lambda s: [
            f'{s}.h', *(f'detail/{s}__{x}' for x in (
                'description.c', 'functions.c', 'functions.h', 'struct.h',
                'type_support.c', 'type_support.h'))], base, snake)

    def stage_cpp(self):
        from rosidl_generator_cpp import generate_cpp
        from rosidl_pycommon import convert_camel_case_to_lower_case_underscore as snake

        def gen(msgs):
            generate_cpp(self.write_args(
                'rosidl_generator_cpp', package_name=self.pkg_name,
                idl_tuples=self.idl_tuples(msgs), ros_interface_dependencies=self.dep_idls,
                output_dir=str(self.out / 'rosidl_generator_cpp' / self.pkg_name),
                template_dir=str(self.templates['rosidl_generator_cpp']),
                target_dependencies=self.target_dependencies(msgs),
                type_description_tuples=self.type_description_tuples(msgs)))
        msgs = self.alive(['idl'])
        self.run_stage('cpp', gen, msgs)
        base = self.out / 'rosidl_generator_cpp' / self.pkg_name / 'msg'
        self.expect('cpp', msgs, lambda s: [
            f'{s}.hpp', *(f'detail/{s}__{x}.hpp' for x in (
                'builder', 'struct', 'traits', 'type_support'))], base, snake)

    def stage_py(self):
        from rosidl_generator_py import generate_py
        from rosidl_pycommon import convert_camel_case_to_lower_case_underscore as snake

        py_root = self.out / 'rosidl_generator_py'
        py_pkg = py_root / self.pkg_name

        def gen(msgs):
            py_pkg.mkdir(parents=True, exist_ok=True)
            (py_pkg / '__init__.py').write_text('')  # as rosidl_generator_py's CMake does
            generate_py(self.write_args(
                'rosidl_generator_py', package_name=self.pkg_name,
                idl_tuples=self.idl_tuples(msgs), ros_interface_dependencies=self.dep_idls,
                output_dir=str(py_pkg),
                template_dir=str(self.templates['rosidl_generator_py']),
                target_dependencies=self.target_dependencies(msgs)), self.typesupports)
        msgs = self.alive(['idl'])
        self.run_stage('py', gen, msgs)
        self.expect('py', msgs, lambda s: [f'_{s}.py', f'_{s}_s.c'], py_pkg / 'msg', snake)

        # compile every generated .py
        pycache = self.out / 'pycache'
        owner = {f'_{snake(m)}.py': m for m in self.msgs}
        compiled_all = True
        for py in sorted(py_pkg.rglob('*.py')):
            rel = py.relative_to(py_root)
            try:
                py_compile.compile(str(py), cfile=str(pycache / rel.with_suffix('.pyc')),
                                   doraise=True)
            except py_compile.PyCompileError as e:
                compiled_all = False
                reason = self.compile_reason(e, py)
                if py.name in owner:
                    self.fail(owner[py.name], 'py', reason, str(e.msg).rstrip())
                else:
                    self.global_failures.append(f'{rel}: {reason}')

        # import every module that compiles and exercise its message class
        self.import_check(py_root, py_pkg, snake, compiled_all)

    def compile_reason(self, e, py):
        exc = e.exc_value
        if isinstance(exc, SyntaxError):
            line = (exc.text or '').strip()
            return f'{type(exc).__name__}: {exc.msg} ({py.name}, line {exc.lineno}: {line!r})'
        return short(exc)

    def forget_package(self):
        for name in [n for n in sys.modules
                     if n == self.pkg_name or n.startswith(self.pkg_name + '.')]:
            del sys.modules[name]

    def exercise(self, m, cls):
        a, b = cls(), cls()
        assert a == b, 'two default-constructed messages differ'
        for field in cls.get_fields_and_field_types():
            setattr(a, field, getattr(b, field))  # the setters' checks accept defaults
        assert a == b, 'a message differs after setting its fields to their defaults'
        repr(a)

    def import_check(self, py_root, py_pkg, snake, compiled_all):
        """Import each message module (in dependency order) and exercise its class.

        The modules are imported one by one under stand-in packages, so that
        one broken module does not hide the others; then, when everything
        compiles, the generated package itself is imported.
        """
        msgs = [m for m in self.order if self.ok(m, 'py')]
        sys.path.insert(0, str(py_root))
        self.forget_package()
        try:
            top = types.ModuleType(self.pkg_name)
            top.__path__ = [str(py_pkg)]
            sub = types.ModuleType(f'{self.pkg_name}.msg')
            sub.__path__ = [str(py_pkg / 'msg')]
            top.msg = sub
            sys.modules[self.pkg_name], sys.modules[sub.__name__] = top, sub
            for m in msgs:
                with captured() as box:
                    try:
                        mod = importlib.import_module(f'{sub.__name__}._{snake(m)}')
                        cls = getattr(mod, m)
                        setattr(sub, m, cls)
                        self.exercise(m, cls)
                        error = None
                    except Exception as e:  # noqa: BLE001
                        error = e, traceback.format_exc()
                if error is not None:
                    self.fail(m, 'py', f'import/construct: {short(error[0])}',
                              error[1].rstrip())
                self.attribute_warnings('py', warning_lines(box), [m])
            self.forget_package()
            if not compiled_all:
                return
            with captured() as box:
                try:
                    mod = importlib.import_module(f'{self.pkg_name}.msg')
                    for m in msgs:
                        getattr(mod, m)
                    error = None
                except Exception as e:  # noqa: BLE001
                    error = e, traceback.format_exc()
            if error is not None:
                self.global_failures.append(f'import {self.pkg_name}.msg: {short(error[0])}')
                self.details.append((f'import {self.pkg_name}.msg', error[1].rstrip()))
            self.attribute_warnings('py', warning_lines(box), msgs)
        finally:
            self.forget_package()
            sys.path.remove(str(py_root))

    def expect(self, stage, msgs, files, base, snake):
        for m in msgs:
            if not self.ok(m, stage):
                continue
            missing = [f for f in files(snake(m)) if not (base / f).is_file()]
            if missing:
                self.fail(m, stage, 'not generated: ' + ', '.join(missing))

    # -- report
    def report(self):
        for m in self.msgs:
            cols = [f'FAIL ({note})' for note in self.notes[m]]
            for s in STAGES:
                text = f'{s} {self.status[m][s]}'
                if self.reasons[m].get(s):
                    text += ' (' + '; '.join(self.reasons[m][s]) + ')'
                cols.append(text)
            print(f'{m}: ' + ', '.join(cols))
        for w in self.global_warnings:
            print(f'warning: {w}')
        for f in self.global_failures:
            print(f'FAIL: {f}')
        if self.details:
            print('\ndetails:')
            for title, text in self.details:
                print(f'--- {title}')
                print('\n'.join('    ' + ln for ln in text.splitlines()))
        failed = [m for m in self.msgs if 'FAIL' in self.status[m].values() or self.notes[m]]
        return failed


def main(argv):
    if len(argv) != 3:
        print(__doc__.split('\n\n')[1], file=sys.stderr)
        print('usage: rosidl_check.py <msg package dir> <output dir>', file=sys.stderr)
        return 2
    start = time.monotonic()
    pkg_dir = pathlib.Path(argv[1]).resolve()
    out_dir = pathlib.Path(argv[2]).resolve()
    if out_dir == pkg_dir or pkg_dir in out_dir.parents:
        print('rosidl_check: choose an output dir outside the package', file=sys.stderr)
        return 2
    out_dir.mkdir(parents=True, exist_ok=True)
    check = Check(pkg_dir, out_dir)
    try:
        check.setup()
        for stage in (check.stage_idl, check.stage_py, check.stage_c, check.stage_cpp):
            stage()
    except SetupError as e:
        print(f'rosidl_check: setup error: {e}', file=sys.stderr)
        return 2
    except ImportError as e:
        print(f'rosidl_check: {e} (run with the venv of .ci/venv.sh)', file=sys.stderr)
        return 2
    failed = check.report()
    n = len(check.msgs)
    verdict = 'FAILED' if failed or check.global_failures else 'ok'
    print(f'rosidl_check {verdict}: {check.pkg_name}: {n} messages, {n - len(failed)} ok, '
          f'{len(failed)} failing; generated code in {out_dir} '
          f'({time.monotonic() - start:.1f} s)')
    return 1 if failed or check.global_failures else 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
