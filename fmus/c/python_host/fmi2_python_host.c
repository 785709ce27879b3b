/*
 * fmi2_python_host.c: the FMI 2.0 co-simulation binary of every pythonfmu softarm FMU
 * (binaries/linux64/<model>.so), which hosts Python. (The native FMUs, models in C, are ../models/.)
 *
 * It implements every FMI 2.0 CS entry point itself and calls the FMU's Python slave class (a pythonfmu
 * Fmi2Slave subclass in resources/) through the CPython API, as pythonfmu 0.7's C++ layer does:
 *   - fmi2Instantiate puts resources/ first on sys.path, executes resources/<slavemodule.txt>.py in a
 *     fresh namespace (__name__ = that module name), takes the class named MODEL_IDENTIFIER from it and
 *     calls it with instance_name=, resources=, logger=, visible= (the keywords pythonfmu passes) and
 *     exceptions_caught=True (fmus/slave_base.py then raises FmiCallError for a refused call);
 *   - every other call is one Python method call: setup_experiment(start, stop|None, tol|None),
 *     enter/exit_initialization_mode(), do_step(t, h) -> bool, terminate(), get_real(vrs) -> list,
 *     set_real(vrs, values) (the same for integer, boolean, string), _get_fmu_state(), _set_fmu_state(s),
 *     the class's _fmu_state_to_bytes(s) / _fmu_state_from_bytes(b); fmi2Reset makes a new instance;
 *   - after each call the slave's log queue (a list of LogMsg with .status, .category, .msg) is emptied
 *     and, when the host instantiated with loggingOn (or called fmi2SetDebugLogging on), passed to the
 *     host's logger, as pythonfmu does; nothing is done when it is empty. Errors of this layer itself
 *     (instantiation, a Python exception) are always logged.
 *
 * No Py* symbol is linked: the CPython API is resolved at run time with dlsym. A process that already
 * runs Python (fmpy, libcosimpy, ecospy) is reused with PyGILState_Ensure/Release. Otherwise the binary
 * finds a libpython, dlopens it RTLD_GLOBAL, initialises it and releases the GIL. The interpreter is
 * chosen in this order (README "Other FMI hosts"):
 *   (a) $SOFTARM_PYTHON, a python executable, asked for its libpython and site-packages;
 *   (b) the interpreter recorded at build time in resources/softarm_python.txt (key=value lines:
 *       executable, libpython, prefix, sitepackages (repeated));
 *   (c) python3 found on $PATH (or /usr/local/bin:/usr/bin:/bin without PATH), asked the same way.
 * Each candidate is asked about itself in a child process (a probe, killed with its process group after
 * $SOFTARM_PYTHON_TIMEOUT seconds, default 30) that also imports numpy; a candidate without a loadable
 * libpython, without numpy or with a numpy that fails to import is skipped before anything is loaded into
 * this process (it can hold one interpreter only); when none is left, fmi2Instantiate logs one message
 * naming everything searched and returns NULL. All softarm binaries of a process start the interpreter
 * under one lock (the process guard below), so it is started once, whichever FMU and thread comes first.
 * The interpreter is never finalised (numpy does not survive Py_Finalize reliably); nothing runs at unload
 * or exit.
 *
 * Host errors FMI forbids are refused with fmi2Error and a log line, never a crash: NULL arrays with
 * nvr > 0, a NULL or non-UTF-8 string, a non-UTF-8 instance name (fmi2Instantiate returns NULL), a second
 * fmi2FreeInstance of one instance (ignored: the live instances are listed).
 *
 * Contract with the Python slave methods: a method may raise. The exception never escapes: its str()
 * (a complete message, e.g. "fmi2GetReal: value reference 99999 does not exist (this FMU has 0..37)")
 * is logged through the host's logger with status fmi2Error and category logStatusError, and the call
 * returns fmi2Error; if the exception has an int attribute fmi2_status (1 warning, 2 discard, 3 error),
 * that status is logged and returned instead. do_step returning False is fmi2Discard. fmi2Fatal is
 * returned only when memory runs out. A wrong GUID, a missing resources folder, a module without the
 * class, or a class whose published contract (softarm_c_abi, fmus/slave_base.py C_BINARY_ABI) differs from
 * this binary's make fmi2Instantiate log an error and return NULL.
 *
 * Every call listed in the call-state table (fmus/slave_base.py CALL_STATES, as fmi2_call_states.h) is
 * checked here before the slave is called, as the slave checks it (see "the call-state check" below).
 * Logging, fmi2SetDebugLogging, the status getters and the unsupported calls are ../common/fmi2_common.c,
 * shared with the native FMUs' layer; fmi2GetDirectionalDerivative, unsupported here, is each layer's own.
 *
 * Compiled by fmus/build.py with ../common/fmi2_common.c: cc -shared -fPIC -O2
 * -DSOFTARM_MODEL_IDENTIFIER=... -DSOFTARM_GUID=... against the FMI 2.0 headers fmpy ships
 * (-I .../fmpy/c-code) and the generated fmi2_call_states.h, linked with -ldl -lpthread only.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <link.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <spawn.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include <wchar.h>

#include "fmi2_common.h"

#ifndef SOFTARM_MODEL_IDENTIFIER
#error "define SOFTARM_MODEL_IDENTIFIER (the class name, e.g. SoftArmPlant)"
#endif
#ifndef SOFTARM_GUID
#error "define SOFTARM_GUID (the modelDescription's guid)"
#endif

/* ------------------------------------------------------------------ the CPython API, by dlsym */
typedef struct _object PyObject;
typedef ptrdiff_t Py_ssize_t;
typedef int PyGILState_STATE;
/* PyMethodDef of the stable ABI (for the built-ins of softarm_fmu_python_api) */
typedef struct {
    const char *ml_name;
    void *ml_meth;
    int ml_flags;
    const char *ml_doc;
} PyMethodDef;
#define METH_FASTCALL 0x0080

#define PY_FUNCTIONS(X)                                                                         \
    X(int, Py_IsInitialized, (void))                                                            \
    X(void, Py_InitializeEx, (int))                                                             \
    X(void *, PyEval_SaveThread, (void))                                                        \
    X(PyGILState_STATE, PyGILState_Ensure, (void))                                              \
    X(void, PyGILState_Release, (PyGILState_STATE))                                             \
    X(void, Py_IncRef, (PyObject *))                                                            \
    X(void, Py_DecRef, (PyObject *))                                                            \
    X(PyObject *, PyImport_ImportModule, (const char *))                                        \
    X(PyObject *, PyObject_GetAttrString, (PyObject *, const char *))                           \
    X(int, PyObject_HasAttrString, (PyObject *, const char *))                                  \
    X(PyObject *, PyObject_Call, (PyObject *, PyObject *, PyObject *))                          \
    X(PyObject *, PyObject_Str, (PyObject *))                                                   \
    X(int, PyObject_IsTrue, (PyObject *))                                                       \
    X(PyObject *, PyUnicode_FromString, (const char *))                                         \
    X(const char *, PyUnicode_AsUTF8, (PyObject *))                                             \
    X(PyObject *, PyUnicode_DecodeFSDefault, (const char *))                                    \
    X(int, PyObject_RichCompareBool, (PyObject *, PyObject *, int))                             \
    X(PyObject *, PyBytes_FromStringAndSize, (const char *, Py_ssize_t))                        \
    X(int, PyBytes_AsStringAndSize, (PyObject *, char **, Py_ssize_t *))                        \
    X(PyObject *, PyTuple_New, (Py_ssize_t))                                                    \
    X(int, PyTuple_SetItem, (PyObject *, Py_ssize_t, PyObject *))                               \
    X(PyObject *, PyList_New, (Py_ssize_t))                                                     \
    X(Py_ssize_t, PyList_Size, (PyObject *))                                                    \
    X(PyObject *, PyList_GetItem, (PyObject *, Py_ssize_t))                                     \
    X(int, PyList_SetItem, (PyObject *, Py_ssize_t, PyObject *))                                \
    X(int, PyList_Insert, (PyObject *, Py_ssize_t, PyObject *))                                 \
    X(int, PyList_SetSlice, (PyObject *, Py_ssize_t, Py_ssize_t, PyObject *))                   \
    X(PyObject *, PySequence_List, (PyObject *))                                                \
    X(PyObject *, PyDict_New, (void))                                                           \
    X(int, PyDict_SetItemString, (PyObject *, const char *, PyObject *))                        \
    X(PyObject *, PyDict_GetItemString, (PyObject *, const char *))                             \
    X(PyObject *, PyDict_GetItem, (PyObject *, PyObject *))                                     \
    X(int, PyDict_SetItem, (PyObject *, PyObject *, PyObject *))                                \
    X(Py_ssize_t, PyTuple_Size, (PyObject *))                                                   \
    X(PyObject *, PyTuple_GetItem, (PyObject *, Py_ssize_t))                                    \
    X(PyObject *, PyLong_FromLong, (long))                                                      \
    X(PyObject *, PyLong_FromUnsignedLong, (unsigned long))                                     \
    X(PyObject *, PyLong_FromVoidPtr, (void *))                                                 \
    X(void *, PyLong_AsVoidPtr, (PyObject *))                                                   \
    X(size_t, PyLong_AsSize_t, (PyObject *))                                                    \
    X(PyObject *, PyCFunction_NewEx, (PyMethodDef *, PyObject *, PyObject *))                   \
    X(void, PyErr_SetString, (PyObject *, const char *))                                        \
    X(long, PyLong_AsLong, (PyObject *))                                                        \
    X(PyObject *, PyFloat_FromDouble, (double))                                                 \
    X(double, PyFloat_AsDouble, (PyObject *))                                                   \
    X(PyObject *, PyBool_FromLong, (long))                                                      \
    X(PyObject *, PyErr_Occurred, (void))                                                       \
    X(void, PyErr_Fetch, (PyObject **, PyObject **, PyObject **))                               \
    X(void, PyErr_NormalizeException, (PyObject **, PyObject **, PyObject **))                  \
    X(void, PyErr_Clear, (void))                                                                \
    X(PyObject *, PyObject_CallMethod, (PyObject *, const char *, const char *, ...))

#define PY_DECLARE(ret, name, args) ret(*name) args;
typedef struct {
    PY_FUNCTIONS(PY_DECLARE)
    void (*Py_SetProgramName)(const wchar_t *); /* optional: absent in future Pythons */
    /* optional (exported since 3.9): calls without building an argument tuple */
    PyObject *(*PyObject_Vectorcall)(PyObject *, PyObject *const *, size_t, PyObject *);
    wchar_t *(*Py_DecodeLocale)(const char *, size_t *);
    PyObject *none;
    PyObject **exc_type_error; /* PyExc_TypeError */
} PyApi;

/* process-wide: one interpreter per process, resolved once */
static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;
static int g_ready = 0;
static int g_host_python = 0; /* the interpreter is the host's (a Python host), not one this binary started */
static PyApi g_py;

/* ------------------------------------------------------------------ the instance */
#define VR_CACHE 16

/* the FMI types with direct access (below): index into VrEntry's arrays and the slave's kind code */
enum { K_REAL, K_INTEGER, K_BOOLEAN, N_DIRECT };

typedef struct {
    size_t n;
    fmi2ValueReference *vrs; /* owned copy */
    PyObject *list;          /* the Python list of ints passed to the getters and setters */
    /* direct access to the slave's instance dict, per FMI type: the attribute names of this request
       (a tuple, once the slave's own getter or setter has checked it), and for a set the fmi_state it
       was checked in (a setter's check depends on the state) */
    PyObject *get_names[N_DIRECT];
    PyObject *set_names[N_DIRECT];
    PyObject *set_state[N_DIRECT];
} VrEntry;

typedef struct Instance_ {
    Fmi2Common fmi; /* first: what fmi2_common.c reads (logger, name, logging, status of the last step) */
    char *resources;
    int visible;
    PyObject *cls;      /* the slave class */
    PyObject *instance; /* the slave object */
    PyObject *queue;    /* its log_queue list */
    PyObject *m_get_real, *m_set_real, *m_get_integer, *m_set_integer;
    PyObject *m_get_boolean, *m_set_boolean, *m_get_string, *m_set_string, *m_do_step;
    /* direct access (slave_base.SoftArmSlave._direct_names): the bound method, the instance dict, the
       interned keys of the two flags read at each direct call and of the failure a refusal in state
       'error' names; all NULL for other slave classes */
    PyObject *m_direct_names, *dict, *key_initialized, *key_state, *key_failure, *py_true;
    /* the last fmi_state value read (a reference held, so that its address names it) and its ST_ index */
    PyObject *state_seen;
    int state_index;
    VrEntry cache[VR_CACHE];
    size_t cache_next;
    PyObject *strings; /* the last fmi2GetString result, kept alive for the host */
    int on_sys_path; /* fmi2Instantiate put resources/ on sys.path: fmi2FreeInstance takes it off */
    struct Instance_ *next_live; /* the live instances of this binary (fmi2FreeInstance checks them) */
} Instance;

/* ------------------------------------------------------------------ the contract with the Python side
   What this binary reads on the Python side, published there as fmus/slave_base.py C_BINARY_ABI (the
   class attribute softarm_c_abi): (version, instance attributes read in the instance dict, methods
   called, the exception attribute that carries an fmi2Status). A slave class that publishes another
   value, or lacks one of the names, is refused at fmi2Instantiate; a class without softarm_c_abi (a
   plain pythonfmu slave) is called through its methods only. */
#define ABI_VERSION 2L
static const char *const ABI_ATTRIBUTES[] = {"initialized", "fmi_state", "failure"};
static const char *const ABI_METHODS[] = {
    "setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "terminate", "do_step",
    "get_real", "set_real", "get_integer", "set_integer", "get_boolean", "set_boolean", "get_string",
    "set_string", "_get_log_queue", "_direct_names", "_get_fmu_state", "_set_fmu_state",
    "_fmu_state_to_bytes", "_fmu_state_from_bytes"};
#define ABI_DIRECT_NAMES 14 /* index of "_direct_names" in ABI_METHODS */
#define ABI_STATUS_ATTRIBUTE "fmi2_status"
#define N_OF(a) (sizeof(a) / sizeof((a)[0]))

/* ------------------------------------------------------------------ logging (fmi2_common.c) */
#define MESSAGE_SIZE 8192 /* the longest message this layer logs, plus 1 */

/* pass the slave's queued messages to the host and empty the queue (GIL held) */
static void drain_log(Instance *s)
{
    if (s->queue == NULL) return;
    Py_ssize_t n = g_py.PyList_Size(s->queue);
    if (n <= 0) {
        if (n < 0) g_py.PyErr_Clear();
        return;
    }
    for (Py_ssize_t i = 0; s->fmi.logging_on && i < n; i++) {
        PyObject *m = g_py.PyList_GetItem(s->queue, i); /* borrowed */
        PyObject *st = m ? g_py.PyObject_GetAttrString(m, "status") : NULL;
        PyObject *cat = m ? g_py.PyObject_GetAttrString(m, "category") : NULL;
        PyObject *msg = m ? g_py.PyObject_GetAttrString(m, "msg") : NULL;
        long status = st ? g_py.PyLong_AsLong(st) : fmi2Error;
        PyObject *text = msg ? g_py.PyObject_Str(msg) : NULL;
        const char *ctext = text ? g_py.PyUnicode_AsUTF8(text) : NULL;
        const char *ccat = (cat && cat != g_py.none) ? g_py.PyUnicode_AsUTF8(cat) : NULL;
        if (g_py.PyErr_Occurred()) g_py.PyErr_Clear();
        if (status < fmi2OK || status > fmi2Fatal) status = fmi2Error;
        fmi2_log(s->fmi.cb, s->fmi.instance_name, (fmi2Status)status, ccat ? ccat : fmi2_status_category(status),
                 ctext ? ctext : "(a log message that could not be read)");
        if (st) g_py.Py_DecRef(st);
        if (cat) g_py.Py_DecRef(cat);
        if (msg) g_py.Py_DecRef(msg);
        if (text) g_py.Py_DecRef(text);
    }
    if (g_py.PyList_SetSlice(s->queue, 0, n, NULL) != 0) g_py.PyErr_Clear();
}

/* the pending Python exception as "Type: message" or its bare str(); clears it; returns the status */
static fmi2Status take_exception(char *out, size_t size, int with_type)
{
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    g_py.PyErr_Fetch(&type, &value, &tb);
    g_py.PyErr_NormalizeException(&type, &value, &tb);
    fmi2Status status = fmi2Error;
    const char *tname = "exception";
    PyObject *tn = type ? g_py.PyObject_GetAttrString(type, "__name__") : NULL;
    if (tn) tname = g_py.PyUnicode_AsUTF8(tn);
    if (g_py.PyErr_Occurred()) g_py.PyErr_Clear();
    PyObject *text = value ? g_py.PyObject_Str(value) : NULL;
    const char *ctext = text ? g_py.PyUnicode_AsUTF8(text) : NULL;
    if (g_py.PyErr_Occurred()) g_py.PyErr_Clear();
    if (value && g_py.PyObject_HasAttrString(value, ABI_STATUS_ATTRIBUTE)) {
        PyObject *code = g_py.PyObject_GetAttrString(value, ABI_STATUS_ATTRIBUTE);
        long c = code ? g_py.PyLong_AsLong(code) : -1;
        if (g_py.PyErr_Occurred()) g_py.PyErr_Clear();
        if (c >= fmi2Warning && c <= fmi2Error) status = (fmi2Status)c;
        if (code) g_py.Py_DecRef(code);
    }
    if (ctext == NULL || ctext[0] == '\0' || with_type)
        snprintf(out, size, "%s%s%s", tname ? tname : "exception", (ctext && ctext[0]) ? ": " : "",
                 ctext ? ctext : "");
    else
        snprintf(out, size, "%s", ctext);
    if (text) g_py.Py_DecRef(text);
    if (tn) g_py.Py_DecRef(tn);
    if (type) g_py.Py_DecRef(type);
    if (value) g_py.Py_DecRef(value);
    if (tb) g_py.Py_DecRef(tb);
    return status;
}

/* a failed Python call: drain the queue, log the exception, return its status (GIL held) */
static fmi2Status fail(Instance *s, const char *call)
{
    char msg[8192];
    fmi2Status status = take_exception(msg, sizeof msg, 0);
    drain_log(s);
    (void)call;
    fmi2_log(s->fmi.cb, s->fmi.instance_name, status, fmi2_status_category(status), msg);
    return status;
}

/* ------------------------------------------------------------------ finding an interpreter */
typedef struct {
    char executable[4096];
    char libpython[4096];
    char prefix[4096];
    char sitepackages[8][4096];
    int n_site;
    int has_numpy;          /* 0 no (or unknown), 1 numpy was imported by the probe */
    char numpy_error[1024]; /* why the probe could not import numpy ("" if it could, or was not asked) */
} Candidate;

static void trim(char *line)
{
    size_t n = strlen(line);
    while (n > 0 && (line[n - 1] == '\n' || line[n - 1] == '\r')) line[--n] = '\0';
}

static void parse_line(Candidate *c, char *line)
{
    trim(line);
    char *eq = strchr(line, '=');
    if (eq == NULL) return;
    *eq = '\0';
    const char *key = line, *val = eq + 1;
    if (strcmp(key, "executable") == 0) snprintf(c->executable, sizeof c->executable, "%s", val);
    else if (strcmp(key, "libpython") == 0) snprintf(c->libpython, sizeof c->libpython, "%s", val);
    else if (strcmp(key, "prefix") == 0) snprintf(c->prefix, sizeof c->prefix, "%s", val);
    else if (strcmp(key, "numpy") == 0) c->has_numpy = atoi(val) == 1;
    else if (strcmp(key, "numpy_error") == 0) snprintf(c->numpy_error, sizeof c->numpy_error, "%s", val);
    else if (strcmp(key, "sitepackages") == 0 && c->n_site < 8)
        snprintf(c->sitepackages[c->n_site++], sizeof c->sitepackages[0], "%s", val);
}

static int is_file(const char *path)
{
    struct stat st;
    return path[0] != '\0' && stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

static int is_executable(const char *path)
{
    return is_file(path) && access(path, X_OK) == 0;
}

/* What the interpreter says about itself (the paths as fmus/build.py records them). numpy is imported
   for real, in the probe's own process: a candidate whose numpy is missing or broken is skipped before
   anything is loaded here (an interpreter started in this process cannot be replaced by another). */
static const char QUERY[] =
    "import sys, sysconfig, site, os\n"
    "d = sysconfig.get_config_var('LIBDIR') or ''\n"
    "n = sysconfig.get_config_var('INSTSONAME') or ''\n"
    "m = sysconfig.get_config_var('MULTIARCH') or ''\n"
    "c = [os.path.join(p, n) for p in (d, os.path.join(sys.base_prefix, 'lib'), os.path.join(d, m)) if n]\n"
    "print('executable=' + sys.executable)\n"
    "print('libpython=' + next((p for p in c if '.so' in n and os.path.isfile(p)), ''))\n"
    "print('prefix=' + sys.base_prefix)\n"
    "[print('sitepackages=' + p) for p in site.getsitepackages() if os.path.isdir(p)]\n"
    "sys.stdout.flush()\n"
    "try:\n"
    "    import numpy\n"
    "    print('numpy=1')\n"
    "except BaseException as e:\n"
    "    t = ' '.join(str(e).split())[:300]\n"
    "    print('numpy=0')\n"
    "    print('numpy_error=' + type(e).__name__ + (': ' + t if t else ''))\n";

#define PROBE_TIMEOUT_DEFAULT 30.0 /* s: a Python start plus a numpy import on a busy machine, with margin */

/* the time-out of one probe [s]: $SOFTARM_PYTHON_TIMEOUT if it is a number > 0, else the default */
static double probe_timeout(void)
{
    const char *text = getenv("SOFTARM_PYTHON_TIMEOUT");
    if (text == NULL || text[0] == '\0') return PROBE_TIMEOUT_DEFAULT;
    char *end;
    double v = strtod(text, &end);
    return (*end == '\0' && v > 0.0 && v <= 86400.0) ? v : PROBE_TIMEOUT_DEFAULT;
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* run `exe -c QUERY` with stdin and stderr on /dev/null, in its own process group; collect its standard
   output into c. Every probe ends within `timeout` seconds: then the whole group is killed. Returns 0
   when the program exited with status 0 and named its prefix, else -1 with a reason in why. */
static int run_probe(const char *exe, Candidate *c, double timeout, char *why, size_t why_size)
{
    int fds[2];
    if (pipe2(fds, O_CLOEXEC) != 0) {
        snprintf(why, why_size, "%s could not be started (pipe: %s)", exe, strerror(errno));
        return -1;
    }
    posix_spawn_file_actions_t actions;
    posix_spawnattr_t attr;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_adddup2(&actions, fds[1], 1);
    posix_spawn_file_actions_addopen(&actions, 2, "/dev/null", O_WRONLY, 0);
    posix_spawnattr_init(&attr);
    sigset_t none, defaults;
    sigemptyset(&none);
    sigemptyset(&defaults);
    sigaddset(&defaults, SIGPIPE);
    sigaddset(&defaults, SIGINT);
    sigaddset(&defaults, SIGTERM);
    posix_spawnattr_setsigmask(&attr, &none); /* a host's blocked signals are not the probe's */
    posix_spawnattr_setsigdefault(&attr, &defaults);
    posix_spawnattr_setpgroup(&attr, 0); /* its own group: a time-out kills what it started as well */
    posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETPGROUP | POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
    char *const argv[] = {(char *)exe, "-c", (char *)QUERY, NULL};
    extern char **environ;
    pid_t pid;
    int rc = posix_spawn(&pid, exe, &actions, &attr, argv, environ);
    posix_spawn_file_actions_destroy(&actions);
    posix_spawnattr_destroy(&attr);
    close(fds[1]);
    if (rc != 0) {
        close(fds[0]);
        snprintf(why, why_size, "%s could not be started (%s)", exe, strerror(rc));
        return -1;
    }
    const double deadline = now_s() + timeout;
    char buf[4200];
    size_t used = 0;
    int timed_out = 0, eof = 0;
    while (!eof) {
        double left = deadline - now_s();
        if (left <= 0.0) {
            timed_out = 1;
            break;
        }
        struct pollfd p = {fds[0], POLLIN, 0};
        int n = poll(&p, 1, (int)(left * 1000.0) + 1);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) continue; /* the deadline is checked above */
        ssize_t got = read(fds[0], buf + used, sizeof buf - 1 - used);
        if (got < 0 && errno == EINTR) continue;
        if (got <= 0) {
            eof = 1;
            break;
        }
        used += (size_t)got;
        buf[used] = '\0';
        char *nl;
        while ((nl = memchr(buf, '\n', used)) != NULL) { /* one complete line at a time */
            *nl = '\0';
            parse_line(c, buf);
            used -= (size_t)(nl + 1 - buf);
            memmove(buf, nl + 1, used);
        }
        if (used == sizeof buf - 1) used = 0; /* an over-long line: dropped */
    }
    close(fds[0]);
    int status = 0;
    pid_t done = 0;
    while (!timed_out) { /* output closed: the program has the rest of the time to exit */
        done = waitpid(pid, &status, WNOHANG);
        if (done != 0 || now_s() >= deadline) break;
        struct timespec pause = {0, 5000000}; /* 5 ms */
        nanosleep(&pause, NULL);
    }
    if (done == 0) { /* still running: the whole group goes */
        timed_out = 1;
        kill(-pid, SIGKILL);
        kill(pid, SIGKILL);
        while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
        }
    }
    if (timed_out) {
        snprintf(why, why_size, "%s did not answer within %g s (killed; SOFTARM_PYTHON_TIMEOUT sets this limit)",
                 exe, timeout);
        return -1;
    }
    if (done < 0) status = 0; /* SIGCHLD ignored by the host: reaped already; the output decides */
    if (!(WIFEXITED(status) && WEXITSTATUS(status) == 0) || c->prefix[0] == '\0') {
        if (WIFSIGNALED(status))
            snprintf(why, why_size, "%s did not answer (killed by signal %d)", exe, WTERMSIG(status));
        else
            snprintf(why, why_size, "%s did not answer (exit status %d)", exe,
                     WIFEXITED(status) ? WEXITSTATUS(status) : -1);
        return -1;
    }
    return 0;
}

/* ask `exe` for its paths: returns 0 on success, else a reason in why */
static int ask_interpreter(const char *exe, Candidate *c, char *why, size_t why_size)
{
    memset(c, 0, sizeof *c);
    if (!is_executable(exe)) {
        snprintf(why, why_size, "%s does not exist or is not executable", exe);
        return -1;
    }
    return run_probe(exe, c, probe_timeout(), why, why_size);
}

/* the interpreter recorded at build time (resources/softarm_python.txt): its executable; -1 if absent */
static int read_record(const char *resources, char *exe, size_t size)
{
    char path[4200];
    snprintf(path, sizeof path, "%s/softarm_python.txt", resources);
    FILE *f = fopen(path, "r");
    if (f == NULL) return -1;
    Candidate c;
    memset(&c, 0, sizeof c);
    char line[4200];
    while (fgets(line, sizeof line, f) != NULL) parse_line(&c, line);
    fclose(f);
    snprintf(exe, size, "%s", c.executable[0] ? c.executable : "(no executable recorded)");
    return 0;
}

static int find_on_path(const char *name, char *out, size_t size)
{
    const char *path = getenv("PATH");
    if (path == NULL || path[0] == '\0') path = "/usr/local/bin:/usr/bin:/bin";
    const char *p = path;
    while (*p) {
        const char *end = strchr(p, ':');
        size_t len = end ? (size_t)(end - p) : strlen(p);
        if (len > 0) {
            snprintf(out, size, "%.*s/%s", (int)len, p, name);
            if (is_executable(out)) return 0;
        }
        if (end == NULL) break;
        p = end + 1;
    }
    return -1;
}

static int resolve(void *lib, int with_init)
{
#define PY_RESOLVE(ret, name, args)                                                             \
    g_py.name = (ret(*) args)dlsym(lib, #name);                                                 \
    if (g_py.name == NULL && (with_init || strcmp(#name, "Py_InitializeEx") != 0)) return -1;
    PY_FUNCTIONS(PY_RESOLVE)
#undef PY_RESOLVE
    g_py.Py_SetProgramName = (void (*)(const wchar_t *))dlsym(lib, "Py_SetProgramName");
    g_py.Py_DecodeLocale = (wchar_t * (*)(const char *, size_t *)) dlsym(lib, "Py_DecodeLocale");
    g_py.PyObject_Vectorcall =
        (PyObject * (*)(PyObject *, PyObject *const *, size_t, PyObject *)) dlsym(lib, "PyObject_Vectorcall");
    g_py.exc_type_error = (PyObject **)dlsym(lib, "PyExc_TypeError");
    g_py.none = (PyObject *)dlsym(lib, "_Py_NoneStruct");
    return g_py.none == NULL ? -1 : 0;
}

/* add the candidate's site-packages to sys.path (site.addsitedir, so that .pth files count) and check
   numpy; GIL held. Returns 0, or -1 with a reason. */
static int prepare_paths(const Candidate *c, char *why, size_t why_size)
{
    PyObject *site = g_py.PyImport_ImportModule("site");
    if (site == NULL) {
        take_exception(why, why_size, 1);
        return -1;
    }
    for (int i = 0; i < c->n_site; i++) {
        PyObject *r = g_py.PyObject_CallMethod(site, "addsitedir", "s", c->sitepackages[i]);
        if (r == NULL) g_py.PyErr_Clear();
        else g_py.Py_DecRef(r);
    }
    g_py.Py_DecRef(site);
    PyObject *np = g_py.PyImport_ImportModule("numpy");
    if (np == NULL) {
        char err[2048];
        take_exception(err, sizeof err, 1);
        snprintf(why, why_size, "numpy cannot be imported (%s)", err);
        return -1;
    }
    g_py.Py_DecRef(np);
    return 0;
}

/* start an interpreter from one probed candidate: 0 on success (GIL released), else -1 and a reason.
   *started is set once an interpreter runs in this process (from then on no other can be tried). */
static int start_candidate(const Candidate *c, int *started, char *why, size_t why_size)
{
    if (!c->has_numpy) {
        const char *e = c->numpy_error;
        if (e[0] == '\0' || strncmp(e, "ModuleNotFoundError: No module named 'numpy'", 44) == 0)
            snprintf(why, why_size, "%s has no numpy", c->executable);
        else
            snprintf(why, why_size, "%s cannot import numpy (%s)", c->executable, e);
        return -1;
    }
    if (!is_file(c->libpython)) {
        snprintf(why, why_size, "%s: libpython '%s' not found (a Python built with --enable-shared is needed)",
                 c->executable, c->libpython);
        return -1;
    }
    void *lib = dlopen(c->libpython, RTLD_NOW | RTLD_GLOBAL);
    if (lib == NULL) {
        snprintf(why, why_size, "%s: %s", c->libpython, dlerror());
        return -1;
    }
    if (resolve(lib, 1) != 0) {
        snprintf(why, why_size, "%s lacks part of the CPython API", c->libpython);
        return -1; /* never dlclose a libpython: it may have run code */
    }
    if (g_py.Py_IsInitialized()) { /* cannot happen under the process guard; never initialise twice */
        snprintf(why, why_size, "%s: an interpreter already runs in this process", c->libpython);
        *started = 1;
        return -1;
    }
    if (g_py.Py_SetProgramName && g_py.Py_DecodeLocale && c->executable[0]) {
        /* the executable decides prefix and, for a virtual environment, its pyvenv.cfg */
        wchar_t *w = g_py.Py_DecodeLocale(c->executable, NULL);
        if (w) g_py.Py_SetProgramName(w); /* kept for the interpreter's lifetime, as required */
    }
    g_py.Py_InitializeEx(0); /* 0: leave the host's signal handlers alone */
    *started = 1;
    int rc = prepare_paths(c, why, why_size);
    g_py.PyEval_SaveThread(); /* any host thread may call from now on */
    return rc;
}

/* ------------------------------------------------------------------ the process-wide guard
   Every softarm FMU binary in a process (each loaded RTLD_LOCAL, with its own copy of this file's static
   data) must agree on who starts the interpreter: two binaries starting one each at the same moment
   crash the process. The guard is this exported object; every binary uses the one of the softarm binary
   loaded first (the first object, in the loader's order, that defines the symbol), found by walking the
   loaded objects, and pins that library so that it stays loaded. */
typedef struct {
    pthread_mutex_t lock;
    int version; /* of this struct's layout */
} ProcessGuard;
#define GUARD_VERSION 1
__attribute__((visibility("default"))) ProcessGuard softarm_fmu_process_guard = {PTHREAD_MUTEX_INITIALIZER,
                                                                                  GUARD_VERSION};

typedef struct {
    char **names;
    size_t n, cap;
} ObjectNames;

static int collect_object(struct dl_phdr_info *info, size_t size, void *data)
{
    (void)size;
    ObjectNames *list = data;
    if (info->dlpi_name == NULL || info->dlpi_name[0] == '\0') return 0; /* the executable, the vdso */
    if (list->n == list->cap) {
        size_t cap = list->cap ? 2 * list->cap : 64;
        char **bigger = realloc(list->names, cap * sizeof *bigger);
        if (bigger == NULL) return 1;
        list->names = bigger;
        list->cap = cap;
    }
    list->names[list->n] = strdup(info->dlpi_name);
    if (list->names[list->n] != NULL) list->n++;
    return 0;
}

static pthread_once_t g_guard_once = PTHREAD_ONCE_INIT;
static ProcessGuard *g_guard = &softarm_fmu_process_guard; /* this binary's own until the search ran */

static void find_guard(void)
{
    ObjectNames list = {NULL, 0, 0};
    dl_iterate_phdr(collect_object, &list); /* in load order; dlopen is not called while it walks */
    for (size_t i = 0; i < list.n; i++) {
        void *h = dlopen(list.names[i], RTLD_LAZY | RTLD_NOLOAD);
        ProcessGuard *g = h ? (ProcessGuard *)dlsym(h, "softarm_fmu_process_guard") : NULL;
        if (g != NULL && g->version == GUARD_VERSION) {
            g_guard = g; /* h stays open: the library that holds the guard is never unloaded */
            break;
        }
        if (h) dlclose(h);
    }
    for (size_t i = 0; i < list.n; i++) free(list.names[i]);
    free(list.names);
}

static ProcessGuard *process_guard(void)
{
    pthread_once(&g_guard_once, find_guard);
    return g_guard;
}

/* make sure an interpreter is running; 0 or -1 with the full search report in why */
static int ensure_python(const char *resources, char *why, size_t why_size)
{
    pthread_mutex_lock(&g_lock);
    if (g_ready) {
        pthread_mutex_unlock(&g_lock);
        return 0;
    }
    ProcessGuard *guard = process_guard();
    pthread_mutex_lock(&guard->lock); /* the same lock in every softarm binary of this process */
    int (*initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (initialized != NULL && initialized()) {
        /* a Python host (fmpy, libcosimpy, ecospy), another softarm FMU or an earlier load of this one */
        if (resolve(RTLD_DEFAULT, 0) == 0) {
            g_ready = 1;
            g_host_python = 1;
            pthread_mutex_unlock(&guard->lock);
            pthread_mutex_unlock(&g_lock);
            return 0;
        }
    }
    char report[8192] = "";
    size_t used = 0;
    char reason[4096];
    Candidate c;
    int ok = -1, started = 0;
    char exe[4096];
    const char *override = getenv("SOFTARM_PYTHON");
    if (override != NULL && override[0] != '\0') {
        if (ask_interpreter(override, &c, reason, sizeof reason) == 0)
            ok = start_candidate(&c, &started, reason, sizeof reason);
        used += snprintf(report + used, sizeof report - used, " (a) SOFTARM_PYTHON=%s: %s;", override,
                         ok == 0 ? "ok" : reason);
    } else {
        used += snprintf(report + used, sizeof report - used, " (a) SOFTARM_PYTHON is not set;");
    }
    if (ok != 0 && !started && used < sizeof report) {
        if (read_record(resources, exe, sizeof exe) == 0) {
            if (ask_interpreter(exe, &c, reason, sizeof reason) == 0)
                ok = start_candidate(&c, &started, reason, sizeof reason);
            used += snprintf(report + used, sizeof report - used, " (b) the build's interpreter %s: %s;", exe,
                             ok == 0 ? "ok" : reason);
        } else {
            used += snprintf(report + used, sizeof report - used, " (b) %s/softarm_python.txt is missing;",
                             resources);
        }
    }
    if (ok != 0 && !started && used < sizeof report) {
        if (find_on_path("python3", exe, sizeof exe) == 0) {
            if (ask_interpreter(exe, &c, reason, sizeof reason) == 0)
                ok = start_candidate(&c, &started, reason, sizeof reason);
            used += snprintf(report + used, sizeof report - used, " (c) python3 on PATH (%s): %s;", exe,
                             ok == 0 ? "ok" : reason);
        } else {
            const char *path = getenv("PATH");
            used += snprintf(report + used, sizeof report - used, " (c) no python3 on PATH=%s;",
                             path && path[0] ? path : "/usr/local/bin:/usr/bin:/bin (default)");
        }
    }
    if (ok == 0) g_ready = 1;
    else
        snprintf(why, why_size,
                 "no usable Python with numpy was found. Searched:%s%s. Point the FMU at an interpreter "
                 "whose environment has numpy with SOFTARM_PYTHON=/path/to/python (a build with a "
                 "shared libpython), or start the host with `eval \"$(softarm env)\"`",
                 report,
                 started ? " (the interpreter started above stays loaded: no other can be started in this "
                           "process)"
                         : "");
    pthread_mutex_unlock(&guard->lock);
    pthread_mutex_unlock(&g_lock);
    return ok;
}

/* ------------------------------------------------------------------ instance set-up */
static char *uri_to_path(const char *uri)
{
    const char *p = uri;
    if (strncmp(p, "file://", 7) == 0) {
        p += 7;
        if (strncmp(p, "localhost/", 10) == 0) p += 9;
    } else if (strncmp(p, "file:", 5) == 0) {
        p += 5;
    }
    size_t n = strlen(p);
    char *out = malloc(n + 1);
    if (out == NULL) return NULL;
    size_t k = 0;
    for (size_t i = 0; i < n; i++) {
        if (p[i] == '%' && i + 2 < n + 1 && p[i + 1] && p[i + 2]) {
            char hex[3] = {p[i + 1], p[i + 2], 0};
            char *end;
            long v = strtol(hex, &end, 16);
            if (*end == '\0') {
                out[k++] = (char)v;
                i += 2;
                continue;
            }
        }
        out[k++] = p[i];
    }
    while (k > 1 && out[k - 1] == '/') k--; /* resources/ without the trailing slash */
    out[k] = '\0';
    return out;
}

static char *read_text(const char *path, size_t *size)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL) return NULL;
    size_t cap = 65536, n = 0;
    char *buf = malloc(cap);
    while (buf) {
        size_t got = fread(buf + n, 1, cap - n, f);
        n += got;
        if (n < cap) break;
        char *bigger = realloc(buf, cap * 2);
        if (bigger == NULL) {
            free(buf);
            buf = NULL;
            break;
        }
        buf = bigger;
        cap *= 2;
    }
    fclose(f);
    if (buf) buf[n < cap ? n : cap - 1] = '\0';
    *size = n;
    return buf;
}

static void clear_entry(VrEntry *e)
{
    PyObject *refs[1 + 3 * N_DIRECT] = {e->list};
    for (size_t k = 0; k < N_DIRECT; k++) {
        refs[1 + k] = e->get_names[k];
        refs[1 + N_DIRECT + k] = e->set_names[k];
        refs[1 + 2 * N_DIRECT + k] = e->set_state[k];
    }
    for (size_t i = 0; i < sizeof refs / sizeof refs[0]; i++)
        if (refs[i]) g_py.Py_DecRef(refs[i]);
    free(e->vrs);
    memset(e, 0, sizeof *e);
}

static void clear_py(Instance *s)
{
    PyObject **refs[] = {&s->m_get_real,    &s->m_set_real,    &s->m_get_integer, &s->m_set_integer,
                         &s->m_get_boolean, &s->m_set_boolean, &s->m_get_string,  &s->m_set_string,
                         &s->m_do_step,     &s->queue,         &s->instance,      &s->strings,
                         &s->m_direct_names, &s->dict,         &s->key_initialized, &s->key_state,
                         &s->key_failure,    &s->py_true,      &s->state_seen};
    for (size_t i = 0; i < sizeof refs / sizeof refs[0]; i++) {
        if (*refs[i]) g_py.Py_DecRef(*refs[i]);
        *refs[i] = NULL;
    }
    for (size_t i = 0; i < VR_CACHE; i++) clear_entry(&s->cache[i]);
    s->cache_next = 0;
}


/* a tuple of Python strings from C strings (a new reference, NULL on error) */
static PyObject *string_tuple(const char *const *names, size_t n)
{
    PyObject *t = g_py.PyTuple_New((Py_ssize_t)n);
    for (size_t i = 0; t && i < n; i++) {
        PyObject *v = g_py.PyUnicode_FromString(names[i]);
        if (v == NULL || g_py.PyTuple_SetItem(t, (Py_ssize_t)i, v) != 0) {
            g_py.Py_DecRef(t);
            return NULL;
        }
    }
    return t;
}

/* the value this binary expects as softarm_c_abi (a new reference, NULL on error) */
static PyObject *expected_abi(void)
{
    PyObject *items[4] = {g_py.PyLong_FromLong(ABI_VERSION), string_tuple(ABI_ATTRIBUTES, N_OF(ABI_ATTRIBUTES)),
                          string_tuple(ABI_METHODS, N_OF(ABI_METHODS)), g_py.PyUnicode_FromString(ABI_STATUS_ATTRIBUTE)};
    PyObject *t = g_py.PyTuple_New(4);
    for (Py_ssize_t i = 0; i < 4; i++) {
        if (t && items[i] && g_py.PyTuple_SetItem(t, i, items[i]) == 0) continue; /* reference stolen */
        if (items[i]) g_py.Py_DecRef(items[i]);
        if (t) g_py.Py_DecRef(t);
        t = NULL;
    }
    return t;
}

/* 1: the slave publishes this binary's contract (direct access may be used); 0: a plain pythonfmu slave;
   -1: a mismatch or a missing name, with a Python TypeError set that says which (GIL held) */
static int check_abi(PyObject *instance)
{
    PyObject *published = g_py.PyObject_GetAttrString(instance, "softarm_c_abi");
    if (published == NULL) {
        g_py.PyErr_Clear();
        return 0;
    }
    PyObject *expected = expected_abi();
    int same = expected ? g_py.PyObject_RichCompareBool(published, expected, 2 /* Py_EQ */) : -1;
    char msg[1024] = "";
    if (same == 0) {
        PyObject *text = g_py.PyObject_Str(published);
        const char *ctext = text ? g_py.PyUnicode_AsUTF8(text) : NULL;
        if (ctext == NULL) g_py.PyErr_Clear();
        snprintf(msg, sizeof msg,
                 "the slave class publishes softarm_c_abi = %.600s, but this binary reads version %ld of that "
                 "contract (fmus/slave_base.py C_BINARY_ABI): the FMU's binary and Python code come from "
                 "different softarm versions; rebuild it with `softarm build`",
                 ctext ? ctext : "(unprintable)", ABI_VERSION);
        if (text) g_py.Py_DecRef(text);
    }
    if (same == 1) { /* the names themselves must exist: a rename that forgot the constant is caught here */
        PyObject *dict = g_py.PyObject_GetAttrString(instance, "__dict__");
        for (size_t i = 0; dict && msg[0] == '\0' && i < N_OF(ABI_ATTRIBUTES); i++)
            if (g_py.PyDict_GetItemString(dict, ABI_ATTRIBUTES[i]) == NULL)
                snprintf(msg, sizeof msg, "the slave instance has no attribute '%s' (softarm_c_abi lists it)",
                         ABI_ATTRIBUTES[i]);
        for (size_t i = 0; msg[0] == '\0' && i < N_OF(ABI_METHODS); i++)
            if (!g_py.PyObject_HasAttrString(instance, ABI_METHODS[i]))
                snprintf(msg, sizeof msg, "the slave class has no method '%s' (softarm_c_abi lists it)",
                         ABI_METHODS[i]);
        if (dict) g_py.Py_DecRef(dict);
        else same = -1;
    }
    g_py.Py_DecRef(published);
    if (expected) g_py.Py_DecRef(expected);
    if (same < 0) return -1; /* a Python error is set */
    if (msg[0] == '\0') return 1;
    if (g_py.exc_type_error != NULL) g_py.PyErr_SetString(*g_py.exc_type_error, msg);
    return -1;
}

/* create the slave object from s->cls (GIL held): pythonfmu's constructor keywords */
static int make_instance(Instance *s)
{
    PyObject *args = g_py.PyTuple_New(0);
    PyObject *kw = g_py.PyDict_New();
    if (args == NULL || kw == NULL) goto fail;
    /* the keywords; exceptions_caught tells the slave that an exception is safe here (fmus/slave_base.py:
       it raises FmiCallError) */
    const char *keys[] = {"instance_name", "resources", "logger", "visible", "exceptions_caught"};
    PyObject *values[] = {g_py.PyUnicode_FromString(s->fmi.instance_name), g_py.PyUnicode_DecodeFSDefault(s->resources),
                          g_py.PyLong_FromVoidPtr((void *)s->fmi.cb), g_py.PyLong_FromLong(s->visible),
                          g_py.PyBool_FromLong(1)};
    int complete = 1;
    for (size_t i = 0; i < sizeof keys / sizeof keys[0]; i++) {
        if (values[i] == NULL || g_py.PyDict_SetItemString(kw, keys[i], values[i]) != 0) complete = 0;
        if (values[i]) g_py.Py_DecRef(values[i]);
    }
    if (!complete) goto fail; /* a Python error is set: reported by the caller */
    s->instance = g_py.PyObject_Call(s->cls, args, kw);
    g_py.Py_DecRef(args);
    g_py.Py_DecRef(kw);
    if (s->instance == NULL) return -1;
    s->queue = g_py.PyObject_CallMethod(s->instance, "_get_log_queue", NULL);
    if (s->queue == NULL) return -1;
    const char *names[] = {"get_real",    "set_real",    "get_integer", "set_integer", "get_boolean",
                           "set_boolean", "get_string",  "set_string",  "do_step"};
    PyObject **slots[] = {&s->m_get_real,    &s->m_set_real,    &s->m_get_integer,
                          &s->m_set_integer, &s->m_get_boolean, &s->m_set_boolean,
                          &s->m_get_string,  &s->m_set_string,  &s->m_do_step};
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++) {
        *slots[i] = g_py.PyObject_GetAttrString(s->instance, names[i]); /* bound once */
        if (*slots[i] == NULL) return -1;
    }
    int abi = check_abi(s->instance);
    if (abi < 0) return -1;
    if (abi == 1) {
        /* SoftArmSlave never replaces its __dict__, so the dict object stays that of the instance */
        s->m_direct_names = g_py.PyObject_GetAttrString(s->instance, ABI_METHODS[ABI_DIRECT_NAMES]);
        s->dict = g_py.PyObject_GetAttrString(s->instance, "__dict__");
        s->key_initialized = g_py.PyUnicode_FromString(ABI_ATTRIBUTES[0]);
        s->key_state = g_py.PyUnicode_FromString(ABI_ATTRIBUTES[1]);
        s->key_failure = g_py.PyUnicode_FromString(ABI_ATTRIBUTES[2]);
        s->py_true = g_py.PyBool_FromLong(1);
        if (!s->m_direct_names || !s->dict || !s->key_initialized || !s->key_state || !s->key_failure ||
            !s->py_true) {
            /* all or none: a partly set block would be used by direct_get/learn/slave_state */
            PyObject **direct[] = {&s->m_direct_names, &s->dict, &s->key_initialized, &s->key_state,
                                   &s->key_failure, &s->py_true};
            for (size_t i = 0; i < sizeof direct / sizeof direct[0]; i++) {
                if (*direct[i]) g_py.Py_DecRef(*direct[i]);
                *direct[i] = NULL;
            }
            return -1;
        }
    }
    return 0;
fail:
    if (args) g_py.Py_DecRef(args);
    if (kw) g_py.Py_DecRef(kw);
    return -1;
}

/* take this instance's resources/ off sys.path again (one entry: each instance put one there), so that a
   process that instantiates many FMUs (a sweep's worker) does not collect dead folders there (GIL held) */
static void leave_sys_path(Instance *s)
{
    if (!s->on_sys_path) return;
    s->on_sys_path = 0;
    PyObject *sys = g_py.PyImport_ImportModule("sys");
    PyObject *sys_path = sys ? g_py.PyObject_GetAttrString(sys, "path") : NULL;
    PyObject *r = sys_path ? g_py.PyObject_CallMethod(sys_path, "remove", "s", s->resources) : NULL;
    if (r) g_py.Py_DecRef(r);
    if (sys_path) g_py.Py_DecRef(sys_path);
    if (sys) g_py.Py_DecRef(sys);
    if (g_py.PyErr_Occurred()) g_py.PyErr_Clear(); /* removed by the host meanwhile: nothing to do */
}

static void free_instance(Instance *s)
{
    if (s == NULL) return;
    if (g_ready && (s->cls || s->instance || s->on_sys_path)) {
        PyGILState_STATE gil = g_py.PyGILState_Ensure();
        drain_log(s);
        clear_py(s);
        if (s->cls) g_py.Py_DecRef(s->cls);
        s->cls = NULL;
        leave_sys_path(s);
        g_py.PyGILState_Release(gil);
    }
    free(s->fmi.instance_name);
    free(s->resources);
    free(s);
}

/* ------------------------------------------------------------------ FMI: general (fmi2GetTypesPlatform,
   fmi2GetVersion, fmi2SetDebugLogging: fmi2_common.c) */
/* the byte offset of the first invalid UTF-8 sequence in text, or -1 if it is all valid UTF-8 */
static long invalid_utf8(const char *text)
{
    const unsigned char *p = (const unsigned char *)text;
    for (long i = 0; p[i];) {
        unsigned char b = p[i];
        int extra = b < 0x80 ? 0 : (b >= 0xC2 && b <= 0xDF) ? 1 : (b >= 0xE0 && b <= 0xEF) ? 2
                                                              : (b >= 0xF0 && b <= 0xF4) ? 3 : -1;
        if (extra < 0) return i;
        for (int k = 1; k <= extra; k++) /* stops at the terminating NUL, which is no continuation byte */
            if ((p[i + k] & 0xC0) != 0x80) return i;
        unsigned char c = p[i + 1];
        if ((b == 0xE0 && c < 0xA0) || (b == 0xED && c > 0x9F) || (b == 0xF0 && c < 0x90) || (b == 0xF4 && c > 0x8F))
            return i; /* over-long forms, UTF-16 surrogates, beyond U+10FFFF */
        i += 1 + extra;
    }
    return -1;
}

/* the instances of this binary that exist: fmi2FreeInstance of anything else is a host error that is
   logged (through the logger of the freed instance, remembered for the last FREED_KEPT ones) and ignored,
   never a second free */
#define FREED_KEPT 64
typedef struct {
    const void *address;
    const fmi2CallbackFunctions *cb;
    char name[128];
} FreedInstance;
static pthread_mutex_t g_instances_lock = PTHREAD_MUTEX_INITIALIZER;
static Instance *g_instances = NULL; /* linked through Instance.next_live */
static FreedInstance g_freed[FREED_KEPT];
static size_t g_freed_next = 0;

static void register_instance(Instance *s)
{
    pthread_mutex_lock(&g_instances_lock);
    s->next_live = g_instances;
    g_instances = s;
    for (size_t i = 0; i < FREED_KEPT; i++) /* the address is in use again */
        if (g_freed[i].address == s) g_freed[i].address = NULL;
    pthread_mutex_unlock(&g_instances_lock);
}

/* take s out of the live list: 1 if it was there, else 0 (then *cb and name tell whom to tell, if known) */
static int unregister_instance(const void *s, const fmi2CallbackFunctions **cb, char *name, size_t size)
{
    int found = 0;
    pthread_mutex_lock(&g_instances_lock);
    for (Instance **p = &g_instances; *p; p = &(*p)->next_live) {
        if (*p == s) {
            Instance *live = *p;
            *p = live->next_live;
            FreedInstance *f = &g_freed[g_freed_next];
            g_freed_next = (g_freed_next + 1) % FREED_KEPT;
            f->address = live;
            f->cb = live->fmi.cb;
            snprintf(f->name, sizeof f->name, "%s", live->fmi.instance_name ? live->fmi.instance_name : "");
            found = 1;
            break;
        }
    }
    if (!found) {
        *cb = NULL;
        for (size_t i = 0; i < FREED_KEPT; i++)
            if (g_freed[i].address == s) {
                *cb = g_freed[i].cb;
                snprintf(name, size, "%s", g_freed[i].name);
            }
    }
    pthread_mutex_unlock(&g_instances_lock);
    return found;
}

/* the interpreter's lock for loading FMU code, shared by every softarm binary of the process: a
   threading.RLock kept in sys.__dict__ under one name, made by whichever FMU comes first (dict.setdefault
   is atomic under the GIL). A new reference, or NULL with a Python error set (GIL held). */
static PyObject *shared_load_lock(PyObject *sys)
{
    PyObject *threading = g_py.PyImport_ImportModule("threading");
    PyObject *fresh = threading ? g_py.PyObject_CallMethod(threading, "RLock", NULL) : NULL;
    PyObject *dict = fresh ? g_py.PyObject_GetAttrString(sys, "__dict__") : NULL;
    PyObject *lock = dict ? g_py.PyObject_CallMethod(dict, "setdefault", "sO", "_softarm_fmu_load_lock", fresh) : NULL;
    if (dict) g_py.Py_DecRef(dict);
    if (fresh) g_py.Py_DecRef(fresh);
    if (threading) g_py.Py_DecRef(threading);
    return lock;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resource_uri,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging_on)
{
    const char *iname = name ? name : "";
    if (cb == NULL) return NULL;
    if (type != fmi2CoSimulation) {
        fmi2_logf(cb, iname, fmi2Error, MESSAGE_SIZE, "fmi2Instantiate: %s is a co-simulation FMU (fmuType %d requested)",
              SOFTARM_MODEL_IDENTIFIER, (int)type);
        return NULL;
    }
    if (guid == NULL || strcmp(guid, SOFTARM_GUID) != 0) {
        fmi2_logf(cb, iname, fmi2Error, MESSAGE_SIZE,
              "fmi2Instantiate: GUID '%s' does not match this FMU's modelDescription.xml (%s has GUID '%s')",
              guid ? guid : "(null)", SOFTARM_MODEL_IDENTIFIER, SOFTARM_GUID);
        return NULL;
    }
    long bad = invalid_utf8(iname);
    if (bad >= 0) {
        /* FMI 2.0 strings are UTF-8; a name in another encoding (Latin-1 "Gelenk\xfc") is refused */
        fmi2_logf(cb, "(instance name not UTF-8)", fmi2Error, MESSAGE_SIZE,
              "fmi2Instantiate: the instance name is not UTF-8 text (byte %ld is 0x%02x); FMI 2.0 strings "
              "are UTF-8: pass the name in UTF-8",
              bad, (unsigned)(unsigned char)iname[bad]);
        return NULL;
    }
    if (resource_uri == NULL || resource_uri[0] == '\0') {
        fmi2_logf(cb, iname, fmi2Error, MESSAGE_SIZE, "fmi2Instantiate: no fmuResourceLocation given (%s needs its resources/)",
              SOFTARM_MODEL_IDENTIFIER);
        return NULL;
    }
    Instance *s = calloc(1, sizeof *s);
    if (s == NULL) return NULL;
    s->fmi.instance_name = strdup(iname);
    s->resources = uri_to_path(resource_uri);
    s->fmi.cb = cb;
    s->fmi.model_identifier = SOFTARM_MODEL_IDENTIFIER;
    s->visible = visible;
    s->fmi.logging_on = logging_on;
    if (s->fmi.instance_name == NULL || s->resources == NULL) {
        free_instance(s);
        return NULL;
    }
    char why[12288];
    if (ensure_python(s->resources, why, sizeof why) != 0) {
        fmi2_logf(cb, iname, fmi2Error, MESSAGE_SIZE, "fmi2Instantiate: %s", why);
        free_instance(s);
        return NULL;
    }
    char path[4300];
    snprintf(path, sizeof path, "%s/slavemodule.txt", s->resources);
    size_t size = 0;
    char *module = read_text(path, &size);
    if (module == NULL) {
        fmi2_logf(cb, iname, fmi2Error, MESSAGE_SIZE, "fmi2Instantiate: cannot read %s (%s)", path, strerror(errno));
        free_instance(s);
        return NULL;
    }
    module[strcspn(module, "\r\n")] = '\0';
    char source_path[4600];
    snprintf(source_path, sizeof source_path, "%s/%s.py", s->resources, module);
    char *source = read_text(source_path, &size);
    if (source == NULL) {
        fmi2_logf(cb, iname, fmi2Error, MESSAGE_SIZE, "fmi2Instantiate: cannot read %s (%s)", source_path, strerror(errno));
        free(module);
        free_instance(s);
        return NULL;
    }

    PyGILState_STATE gil = g_py.PyGILState_Ensure();
    int ok = 0;
    char msg[8192] = "";
    PyObject *sys = NULL, *sys_path = NULL, *res = NULL, *builtins = NULL, *ns = NULL, *code = NULL;
    PyObject *src = NULL, *r = NULL, *tmp = NULL, *load_lock = NULL;
    /* resources first on sys.path, as pythonfmu does (the bundled packages import from there) */
    sys = g_py.PyImport_ImportModule("sys");
    /* one FMU's code is loaded at a time in this interpreter: the FMUs of one build share their bundled
       package, and two threads importing its modules in different orders are refused by Python's import
       locks (_DeadlockError); waiting for the lock releases the GIL */
    load_lock = sys ? shared_load_lock(sys) : NULL;
    if (load_lock == NULL) goto py_error;
    tmp = g_py.PyObject_CallMethod(load_lock, "acquire", NULL);
    if (tmp == NULL) {
        g_py.Py_DecRef(load_lock);
        load_lock = NULL;
        goto py_error;
    }
    g_py.Py_DecRef(tmp);
    tmp = NULL;
    sys_path = sys ? g_py.PyObject_GetAttrString(sys, "path") : NULL;
    res = g_py.PyUnicode_DecodeFSDefault(s->resources); /* a path: any bytes, as os.fsdecode gives them */
    if (sys_path == NULL || res == NULL || g_py.PyList_Insert(sys_path, 0, res) != 0) goto py_error;
    s->on_sys_path = 1;
    builtins = g_py.PyImport_ImportModule("builtins");
    ns = g_py.PyDict_New();
    if (builtins == NULL || ns == NULL) goto py_error;
    g_py.PyDict_SetItemString(ns, "__builtins__", builtins);
    tmp = g_py.PyUnicode_FromString(module);
    if (tmp == NULL) goto py_error;
    g_py.PyDict_SetItemString(ns, "__name__", tmp);
    g_py.Py_DecRef(tmp);
    tmp = g_py.PyUnicode_DecodeFSDefault(source_path);
    if (tmp == NULL) goto py_error;
    g_py.PyDict_SetItemString(ns, "__file__", tmp);
    g_py.Py_DecRef(tmp);
    tmp = NULL;
    src = g_py.PyBytes_FromStringAndSize(source, (Py_ssize_t)size);
    code = src ? g_py.PyObject_CallMethod(builtins, "compile", "Oss", src, source_path, "exec") : NULL;
    if (code == NULL) goto py_error;
    r = g_py.PyObject_CallMethod(builtins, "exec", "OO", code, ns);
    if (r == NULL) goto py_error;
    s->cls = g_py.PyDict_GetItemString(ns, SOFTARM_MODEL_IDENTIFIER); /* borrowed */
    if (s->cls == NULL) {
        snprintf(msg, sizeof msg, "fmi2Instantiate: %s defines no class %s", source_path,
                 SOFTARM_MODEL_IDENTIFIER);
        goto logged_error;
    }
    g_py.Py_IncRef(s->cls);
    if (make_instance(s) != 0) goto py_error;
    drain_log(s);
    ok = 1;
    goto done;
py_error : {
    char err[6144];
    take_exception(err, sizeof err, 1);
    snprintf(msg, sizeof msg, "fmi2Instantiate of %s from %s failed: %s", SOFTARM_MODEL_IDENTIFIER,
             source_path, err);
}
logged_error:
    drain_log(s);
    fmi2_log(cb, iname, fmi2Error, "logStatusError", msg);
done:
    if (load_lock) {
        PyObject *released = g_py.PyObject_CallMethod(load_lock, "release", NULL);
        if (released) g_py.Py_DecRef(released);
        else g_py.PyErr_Clear();
        g_py.Py_DecRef(load_lock);
    }
    if (r) g_py.Py_DecRef(r);
    if (code) g_py.Py_DecRef(code);
    if (src) g_py.Py_DecRef(src);
    if (ns) g_py.Py_DecRef(ns);
    if (builtins) g_py.Py_DecRef(builtins);
    if (res) g_py.Py_DecRef(res);
    if (sys_path) g_py.Py_DecRef(sys_path);
    if (sys) g_py.Py_DecRef(sys);
    g_py.PyGILState_Release(gil);
    free(module);
    free(source);
    if (!ok) {
        free_instance(s);
        return NULL;
    }
    register_instance(s);
    return s;
}

void fmi2FreeInstance(fmi2Component c)
{
    if (c == NULL) return;
    const fmi2CallbackFunctions *cb = NULL;
    char name[128] = "";
    if (!unregister_instance(c, &cb, name, sizeof name)) {
        /* FMI forbids it (the pointer is dangling): nothing of it is read; said once, if we know whom to */
        if (cb) fmi2_logf(cb, name, fmi2Error, MESSAGE_SIZE, "fmi2FreeInstance: this instance was freed already (the call is ignored)");
        else fprintf(stderr, "%s: fmi2FreeInstance(%p): not an instance of this FMU, or freed already; ignored\n",
                     SOFTARM_MODEL_IDENTIFIER, c);
        return;
    }
    free_instance((Instance *)c);
}

/* ------------------------------------------------------------------ the call-state check
   The slave keeps its FMI state (fmi_state, one of slave_base.STATES) and checks every call against
   CALL_STATES itself; this binary checks the same table (fmi2_call_states.h, generated from it) before it
   calls the slave, with the slave's message, so that a call its state forbids never enters Python. A
   set is the exception: the slave checks each variable first (its message says when that variable can
   be set) and the call after that, so a set is left to the slave. GIL held. */

/* the slave's state as an ST_ index, or -1 if it cannot be read (a plain pythonfmu slave, which checks
   nothing, or an unknown value): then the slave decides */
static int slave_state(Instance *s)
{
    if (s->dict == NULL) return -1;
    PyObject *state = g_py.PyDict_GetItem(s->dict, s->key_state); /* borrowed */
    if (state == NULL) return -1;
    if (state == s->state_seen) return s->state_index; /* the state strings are the module's constants */
    const char *name = g_py.PyUnicode_AsUTF8(state);
    if (name == NULL) {
        g_py.PyErr_Clear();
        return -1;
    }
    for (int k = 0; k < FMI2_N_STATES; k++) {
        if (strcmp(name, FMI2_STATE_NAMES[k]) == 0) {
            g_py.Py_IncRef(state);
            if (s->state_seen) g_py.Py_DecRef(s->state_seen);
            s->state_seen = state;
            s->state_index = k;
            return k;
        }
    }
    return -1;
}

/* fmi2OK if the slave's state allows a call of this mask, else the refusal, logged (fmi2Error) */
static fmi2Status check_state(Instance *s, unsigned mask, const char *call)
{
    int state = slave_state(s);
    if (state < 0 || FMI2_ALLOWS(mask, state)) return fmi2OK;
    const char *failure = NULL;
    if (state == ST_ERROR) {
        PyObject *text = g_py.PyDict_GetItem(s->dict, s->key_failure); /* borrowed: a str or None */
        failure = (text != NULL && text != g_py.none) ? g_py.PyUnicode_AsUTF8(text) : NULL;
        if (failure == NULL) g_py.PyErr_Clear();
        else if (failure[0] == '\0') failure = NULL; /* named only when not empty, as the slave does */
    }
    return fmi2_refuse_state(&s->fmi, call, state, failure, MESSAGE_SIZE);
}

/* ------------------------------------------------------------------ FMI: calls without values */
static fmi2Status finish(Instance *s, PyObject *r, const char *call)
{
    if (r == NULL) return fail(s, call);
    g_py.Py_DecRef(r);
    drain_log(s);
    return fmi2OK;
}

#define ENTER(c)                                                                                \
    Instance *s = (Instance *)(c);                                                              \
    if (s == NULL || s->instance == NULL) return fmi2Error;                                     \
    PyGILState_STATE gil = g_py.PyGILState_Ensure();                                            \
    fmi2Status status;
#define LEAVE                                                                                   \
    g_py.PyGILState_Release(gil);                                                               \
    return status;
/* the first check of a call of CALL_STATES (after ENTER and any NULL-argument check) */
#define CHECK_STATE(call)                                                                       \
    if ((status = check_state(s, MASK_##call, #call)) != fmi2OK) {                              \
        LEAVE                                                                                   \
    }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop)
{
    ENTER(c)
    CHECK_STATE(fmi2SetupExperiment)
    PyObject *py_stop = stop_defined ? g_py.PyFloat_FromDouble(stop) : (g_py.Py_IncRef(g_py.none), g_py.none);
    PyObject *py_tol = tol_defined ? g_py.PyFloat_FromDouble(tol) : (g_py.Py_IncRef(g_py.none), g_py.none);
    PyObject *r = g_py.PyObject_CallMethod(s->instance, "setup_experiment", "(dOO)", start, py_stop, py_tol);
    g_py.Py_DecRef(py_stop);
    g_py.Py_DecRef(py_tol);
    status = finish(s, r, "fmi2SetupExperiment");
    if (status == fmi2OK) s->fmi.last_successful_time = start; /* a refused call moves nothing */
    LEAVE
}

static fmi2Status call0(fmi2Component c, const char *method, unsigned mask, const char *call)
{
    ENTER(c)
    if ((status = check_state(s, mask, call)) != fmi2OK) {
        LEAVE
    }
    status = finish(s, g_py.PyObject_CallMethod(s->instance, method, NULL), call);
    LEAVE
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    return call0(c, "enter_initialization_mode", MASK_fmi2EnterInitializationMode, "fmi2EnterInitializationMode");
}
fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    return call0(c, "exit_initialization_mode", MASK_fmi2ExitInitializationMode, "fmi2ExitInitializationMode");
}
fmi2Status fmi2Terminate(fmi2Component c) { return call0(c, "terminate", MASK_fmi2Terminate, "fmi2Terminate"); }

fmi2Status fmi2Reset(fmi2Component c)
{
    /* pythonfmu makes a new slave object: the instantiated state by construction */
    ENTER(c)
    drain_log(s);
    clear_py(s);
    status = make_instance(s) == 0 ? (drain_log(s), fmi2OK) : fail(s, "fmi2Reset");
    s->fmi.last_step_status = fmi2OK;
    s->fmi.last_successful_time = 0.0;
    LEAVE
}

/* callable(args[0..n-1]) (GIL held; the arguments stay owned by the caller) */
static PyObject *call_n(PyObject *callable, PyObject *const *args, size_t n)
{
    if (g_py.PyObject_Vectorcall != NULL) return g_py.PyObject_Vectorcall(callable, args, n, NULL);
    PyObject *tuple = g_py.PyTuple_New((Py_ssize_t)n);
    if (tuple == NULL) return NULL;
    for (size_t i = 0; i < n; i++) {
        g_py.Py_IncRef(args[i]);
        g_py.PyTuple_SetItem(tuple, (Py_ssize_t)i, args[i]);
    }
    PyObject *r = g_py.PyObject_Call(callable, tuple, NULL);
    g_py.Py_DecRef(tuple);
    return r;
}

/* ------------------------------------------------------------------ FMI: values */
/* the Python list of value references of this request, built once per distinct request (GIL held) */
static VrEntry *find_entry(Instance *s, const fmi2ValueReference vr[], size_t n)
{
    for (size_t i = 0; i < VR_CACHE; i++) {
        VrEntry *e = &s->cache[i];
        if (e->list && e->n == n && memcmp(e->vrs, vr, n * sizeof vr[0]) == 0) return e;
    }
    return NULL;
}

static PyObject *vr_list(Instance *s, const fmi2ValueReference vr[], size_t n)
{
    VrEntry *found = find_entry(s, vr, n);
    if (found != NULL) return found->list;
    PyObject *list = g_py.PyList_New((Py_ssize_t)n);
    if (list == NULL) return NULL;
    for (size_t i = 0; i < n; i++) {
        PyObject *v = g_py.PyLong_FromUnsignedLong(vr[i]);
        if (v == NULL) {
            g_py.Py_DecRef(list);
            return NULL;
        }
        g_py.PyList_SetItem(list, (Py_ssize_t)i, v);
    }
    fmi2ValueReference *copy = malloc(n * sizeof vr[0] + 1);
    if (copy == NULL) return list; /* used once, uncached: the caller releases it */
    memcpy(copy, vr, n * sizeof vr[0]);
    VrEntry *e = &s->cache[s->cache_next];
    s->cache_next = (s->cache_next + 1) % VR_CACHE;
    clear_entry(e);
    e->n = n;
    e->vrs = copy;
    e->list = list;
    return list;
}

/* ------------------------------------------------------------------ direct access
   A host asks for the same value references at every step. Once the slave's own getter or setter has
   checked a request, slave_base.SoftArmSlave._direct_names gives its attribute names, and later calls
   read or write the instance dict here, without a Python frame: the values the methods would return or
   store (they do `float(attr)`, `int(attr)`, `bool(attr)` and `dict.update(zip(names, values))`). Anything
   unusual (a missing attribute, a value of another type) takes the methods' path instead. All with the
   GIL held. */

/* element i of a C array of FMI type kind from a Python value, as float(v), int(v), bool(v) would give it
   (a float for an Integer raises): 0, or -1 with a Python error set */
static int from_python(int kind, PyObject *v, void *out, size_t i)
{
    if (kind == K_REAL) {
        double d = g_py.PyFloat_AsDouble(v);
        if (d == -1.0 && g_py.PyErr_Occurred()) return -1;
        ((fmi2Real *)out)[i] = d;
    } else if (kind == K_INTEGER) {
        long l = g_py.PyLong_AsLong(v);
        if (l == -1 && g_py.PyErr_Occurred()) return -1;
        ((fmi2Integer *)out)[i] = (fmi2Integer)l;
    } else {
        int b = g_py.PyObject_IsTrue(v);
        if (b < 0) return -1;
        ((fmi2Boolean *)out)[i] = b;
    }
    return 0;
}

/* the Python value of element i of a C array of FMI type kind (a new reference, NULL on error) */
static PyObject *to_python(int kind, const void *in, size_t i)
{
    if (kind == K_REAL) return g_py.PyFloat_FromDouble(((const fmi2Real *)in)[i]);
    if (kind == K_INTEGER) return g_py.PyLong_FromLong(((const fmi2Integer *)in)[i]);
    return g_py.PyBool_FromLong(((const fmi2Boolean *)in)[i]);
}

/* fill out[0..n-1] from the dict: 1 if answered, 0 if the caller must call the slave's getter */
static int direct_get(Instance *s, int kind, const fmi2ValueReference vr[], size_t n, void *out)
{
    if (s->dict == NULL) return 0;
    VrEntry *e = find_entry(s, vr, n);
    if (e == NULL || e->get_names[kind] == NULL || e->get_names[kind] == g_py.none) return 0;
    /* the getters answer from the dict only once initialised (before, outputs follow the inputs) */
    if (g_py.PyDict_GetItem(s->dict, s->key_initialized) != s->py_true) return 0;
    for (size_t i = 0; i < n; i++) {
        PyObject *v = g_py.PyDict_GetItem(s->dict, g_py.PyTuple_GetItem(e->get_names[kind], (Py_ssize_t)i));
        if (v == NULL) return 0;
        if (from_python(kind, v, out, i) < 0) { /* a value of another type: the getter converts it */
            g_py.PyErr_Clear();
            return 0;
        }
    }
    return 1;
}

/* store in[0..n-1] in the dict: 1 if done, 0 if the caller must call the slave's setter */
static int direct_set(Instance *s, int kind, const fmi2ValueReference vr[], size_t n, const void *in)
{
    if (s->dict == NULL) return 0;
    VrEntry *e = find_entry(s, vr, n);
    if (e == NULL || e->set_names[kind] == NULL || e->set_names[kind] == g_py.none) return 0;
    if (g_py.PyDict_GetItem(s->dict, s->key_state) != e->set_state[kind]) return 0; /* checked in another state */
    for (size_t i = 0; i < n; i++) {
        PyObject *v = to_python(kind, in, i);
        int rc = v ? g_py.PyDict_SetItem(s->dict, g_py.PyTuple_GetItem(e->set_names[kind], (Py_ssize_t)i), v) : -1;
        if (v) g_py.Py_DecRef(v);
        if (rc < 0) { /* out of memory: the setter sets them all again, or reports it */
            g_py.PyErr_Clear();
            return 0;
        }
    }
    return 1;
}

/* after the slave's getter or setter accepted this request: note its attribute names for direct access */
static void learn(Instance *s, int kind, int setting, const fmi2ValueReference vr[], size_t n)
{
    if (s->m_direct_names == NULL || s->dict == NULL) return;
    VrEntry *e = find_entry(s, vr, n);
    if (e == NULL) return;
    PyObject *state = setting ? g_py.PyDict_GetItem(s->dict, s->key_state) : NULL; /* borrowed */
    PyObject **slot = setting ? &e->set_names[kind] : &e->get_names[kind];
    if (*slot == g_py.none) return; /* the slave answers this request itself, always (a subclass) */
    if (*slot != NULL && (!setting || e->set_state[kind] == state)) return;
    if (setting && state == NULL) return;
    if (state) g_py.Py_IncRef(state); /* held across the Python call below */
    PyObject *args[3] = {g_py.PyLong_FromLong(kind), g_py.PyBool_FromLong(setting), e->list};
    PyObject *names = (args[0] && args[1]) ? call_n(s->m_direct_names, args, 3) : NULL;
    for (size_t i = 0; i < 2; i++)
        if (args[i]) g_py.Py_DecRef(args[i]);
    if (names != NULL && names != g_py.none && g_py.PyTuple_Size(names) != (Py_ssize_t)n) {
        g_py.Py_DecRef(names); /* not checked yet (an empty tuple): asked again after the next call */
        names = NULL;
    }
    if (names == NULL) {
        g_py.PyErr_Clear();
        if (state) g_py.Py_DecRef(state);
        return;
    }
    if (*slot) g_py.Py_DecRef(*slot);
    *slot = names; /* None: remembered, so that the slave is not asked again for this request */
    if (setting) {
        if (e->set_state[kind]) g_py.Py_DecRef(e->set_state[kind]);
        e->set_state[kind] = state; /* the reference taken above */
    } else if (state) {
        g_py.Py_DecRef(state);
    }
}

static int cached(Instance *s, PyObject *list)
{
    for (size_t i = 0; i < VR_CACHE; i++)
        if (s->cache[i].list == list) return 1;
    return 0;
}

/* call getter(vrs) and return the result as a list of n items, or NULL with a Python error set */
static PyObject *get_values(Instance *s, PyObject *getter, const fmi2ValueReference vr[], size_t n)
{
    PyObject *vrs = vr_list(s, vr, n);
    if (vrs == NULL) return NULL;
    PyObject *r = call_n(getter, &vrs, 1);
    if (!cached(s, vrs)) g_py.Py_DecRef(vrs);
    if (r == NULL) return NULL;
    Py_ssize_t len = g_py.PyList_Size(r);
    if (len < 0) { /* not a list: any sequence will do */
        g_py.PyErr_Clear();
        PyObject *l = g_py.PySequence_List(r);
        g_py.Py_DecRef(r);
        if (l == NULL) return NULL;
        r = l;
        len = g_py.PyList_Size(r);
    }
    if ((size_t)len != n) {
        g_py.Py_DecRef(r);
        return NULL; /* reported by the caller */
    }
    return r;
}

static fmi2Status wrong_count(Instance *s, const char *call, size_t n)
{
    if (g_py.PyErr_Occurred()) return fail(s, call);
    drain_log(s);
    fmi2_logf(s->fmi.cb, s->fmi.instance_name, fmi2Error, MESSAGE_SIZE, "%s: the slave returned another number of values than the %zu asked for",
          call, n);
    return fmi2Error;
}

static const char *const GET_CALLS[N_DIRECT] = {"fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean"};
static const char *const SET_CALLS[N_DIRECT] = {"fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean"};
static const unsigned GET_MASKS[N_DIRECT] = {MASK_fmi2GetReal, MASK_fmi2GetInteger, MASK_fmi2GetBoolean};

/* fmi2GetReal, fmi2GetInteger, fmi2GetBoolean: directly, else through the slave's getter */
/* FMI forbids NULL arrays for n > 0; refused before anything is read (an error, not a crash) */
#define CHECK_ARRAYS(call, vr, n, value)                                                        \
    if ((n) > 0 && ((vr) == NULL || (value) == NULL)) {                                         \
        fmi2_logf(s->fmi.cb, s->fmi.instance_name, fmi2Error, MESSAGE_SIZE, "%s: %s is NULL with nvr = %zu", call,         \
              (vr) == NULL ? "the value reference array" : "the value array", (size_t)(n));     \
        status = fmi2Error;                                                                     \
        LEAVE                                                                                   \
    }

static fmi2Status get_numbers(fmi2Component c, int kind, const fmi2ValueReference vr[], size_t n, void *value)
{
    ENTER(c)
    CHECK_ARRAYS(GET_CALLS[kind], vr, n, value)
    if ((status = check_state(s, GET_MASKS[kind], GET_CALLS[kind])) != fmi2OK) {
        LEAVE
    }
    if (direct_get(s, kind, vr, n, value)) {
        status = fmi2OK;
        LEAVE
    }
    PyObject *getter = kind == K_REAL ? s->m_get_real : kind == K_INTEGER ? s->m_get_integer : s->m_get_boolean;
    PyObject *r = get_values(s, getter, vr, n);
    if (r == NULL) {
        status = wrong_count(s, GET_CALLS[kind], n);
        LEAVE
    }
    for (size_t i = 0; i < n; i++)
        if (from_python(kind, g_py.PyList_GetItem(r, (Py_ssize_t)i), value, i) < 0) break;
    g_py.Py_DecRef(r);
    status = g_py.PyErr_Occurred() ? fail(s, GET_CALLS[kind]) : fmi2OK;
    if (status == fmi2OK) {
        drain_log(s);
        learn(s, kind, 0, vr, n);
    }
    LEAVE
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real value[])
{
    return get_numbers(c, K_REAL, vr, n, value);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer value[])
{
    return get_numbers(c, K_INTEGER, vr, n, value);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[])
{
    return get_numbers(c, K_BOOLEAN, vr, n, value);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String value[])
{
    ENTER(c)
    CHECK_ARRAYS("fmi2GetString", vr, n, value)
    CHECK_STATE(fmi2GetString)
    PyObject *r = get_values(s, s->m_get_string, vr, n);
    if (r == NULL) {
        status = wrong_count(s, "fmi2GetString", n);
        LEAVE
    }
    /* the strings stay valid until the next fmi2GetString on this instance */
    PyObject *texts = g_py.PyList_New((Py_ssize_t)n);
    status = fmi2OK;
    for (size_t i = 0; texts && i < n; i++) {
        PyObject *t = g_py.PyObject_Str(g_py.PyList_GetItem(r, (Py_ssize_t)i));
        const char *ct = t ? g_py.PyUnicode_AsUTF8(t) : NULL;
        if (ct == NULL) {
            if (t) g_py.Py_DecRef(t);
            status = fail(s, "fmi2GetString");
            break;
        }
        g_py.PyList_SetItem(texts, (Py_ssize_t)i, t);
        value[i] = ct;
    }
    g_py.Py_DecRef(r);
    if (texts == NULL) status = fail(s, "fmi2GetString");
    else {
        if (s->strings) g_py.Py_DecRef(s->strings);
        s->strings = texts;
    }
    if (status == fmi2OK) drain_log(s);
    LEAVE
}

static fmi2Status set_values(Instance *s, PyObject *setter, const fmi2ValueReference vr[], size_t n,
                             PyObject *values, const char *call)
{
    if (values == NULL) return fail(s, call);
    PyObject *vrs = vr_list(s, vr, n);
    if (vrs == NULL) {
        g_py.Py_DecRef(values);
        return fail(s, call);
    }
    PyObject *args[2] = {vrs, values};
    PyObject *r = call_n(setter, args, 2);
    g_py.Py_DecRef(values);
    if (!cached(s, vrs)) g_py.Py_DecRef(vrs);
    return finish(s, r, call);
}

/* fmi2SetReal, fmi2SetInteger, fmi2SetBoolean: directly, else through the slave's setter */
static fmi2Status set_numbers(fmi2Component c, int kind, const fmi2ValueReference vr[], size_t n,
                              const void *value)
{
    ENTER(c)
    CHECK_ARRAYS(SET_CALLS[kind], vr, n, value)
    if (direct_set(s, kind, vr, n, value)) {
        status = fmi2OK;
        LEAVE
    }
    PyObject *values = g_py.PyList_New((Py_ssize_t)n);
    for (size_t i = 0; values && i < n; i++) g_py.PyList_SetItem(values, (Py_ssize_t)i, to_python(kind, value, i));
    PyObject *setter = kind == K_REAL ? s->m_set_real : kind == K_INTEGER ? s->m_set_integer : s->m_set_boolean;
    status = set_values(s, setter, vr, n, values, SET_CALLS[kind]);
    if (status == fmi2OK) learn(s, kind, 1, vr, n);
    LEAVE
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real value[])
{
    return set_numbers(c, K_REAL, vr, n, value);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[])
{
    return set_numbers(c, K_INTEGER, vr, n, value);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[])
{
    return set_numbers(c, K_BOOLEAN, vr, n, value);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String value[])
{
    ENTER(c)
    CHECK_ARRAYS("fmi2SetString", vr, n, value)
    for (size_t i = 0; i < n; i++) {
        if (value[i] == NULL) { /* FMI has no NULL string: refused, nothing is set */
            fmi2_logf(s->fmi.cb, s->fmi.instance_name, fmi2Error, MESSAGE_SIZE,
                  "fmi2SetString: value %zu (value reference %u) is NULL: pass \"\" for an empty string", i,
                  (unsigned)vr[i]);
            status = fmi2Error;
            LEAVE
        }
        long bad = invalid_utf8(value[i]);
        if (bad >= 0) {
            fmi2_logf(s->fmi.cb, s->fmi.instance_name, fmi2Error, MESSAGE_SIZE,
                  "fmi2SetString: value %zu (value reference %u) is not UTF-8 text (byte %ld is 0x%02x); FMI 2.0 "
                  "strings are UTF-8", i, (unsigned)vr[i], bad, (unsigned)(unsigned char)value[i][bad]);
            status = fmi2Error;
            LEAVE
        }
    }
    PyObject *values = g_py.PyList_New((Py_ssize_t)n);
    for (size_t i = 0; values && i < n; i++)
        g_py.PyList_SetItem(values, (Py_ssize_t)i, g_py.PyUnicode_FromString(value[i]));
    status = set_values(s, s->m_set_string, vr, n, values, "fmi2SetString");
    LEAVE
}

/* ------------------------------------------------------------------ FMI: stepping */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_prior)
{
    (void)no_prior;
    ENTER(c)
    CHECK_STATE(fmi2DoStep)
    PyObject *args[2] = {g_py.PyFloat_FromDouble(t), g_py.PyFloat_FromDouble(h)};
    PyObject *r = (args[0] && args[1]) ? call_n(s->m_do_step, args, 2) : NULL;
    if (args[0]) g_py.Py_DecRef(args[0]);
    if (args[1]) g_py.Py_DecRef(args[1]);
    if (r == NULL) {
        status = fail(s, "fmi2DoStep");
        LEAVE
    }
    int truth = g_py.PyObject_IsTrue(r);
    g_py.Py_DecRef(r);
    if (truth < 0) {
        status = fail(s, "fmi2DoStep");
        LEAVE
    }
    drain_log(s);
    status = truth ? fmi2OK : fmi2Discard;
    s->fmi.last_step_status = status;
    if (truth) s->fmi.last_successful_time = t + h;
    LEAVE
}

/* fmi2CancelStep, the status queries (fmi2GetStatus & co) and the unsupported calls: fmi2_common.c */

/* ------------------------------------------------------------------ FMI: not supported */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[])
{
    (void)u, (void)nu, (void)z, (void)nz, (void)dv, (void)dz;
    return fmi2_unsupported(c, "fmi2GetDirectionalDerivative");
}

/* ------------------------------------------------------------------ FMI: state */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    ENTER(c)
    CHECK_STATE(fmi2GetFMUstate)
    PyObject *r = g_py.PyObject_CallMethod(s->instance, "_get_fmu_state", NULL);
    if (r == NULL) {
        status = fail(s, "fmi2GetFMUstate");
        LEAVE
    }
    if (*state != NULL) g_py.Py_DecRef((PyObject *)*state); /* FMI: an earlier state may be overwritten */
    *state = r;
    drain_log(s);
    status = fmi2OK;
    LEAVE
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    ENTER(c)
    CHECK_STATE(fmi2SetFMUstate)
    if (state == NULL) {
        fmi2_logf(s->fmi.cb, s->fmi.instance_name, fmi2Error, MESSAGE_SIZE, "fmi2SetFMUstate: the state is NULL");
        status = fmi2Error;
        LEAVE
    }
    status = finish(s, g_py.PyObject_CallMethod(s->instance, "_set_fmu_state", "(O)", (PyObject *)state),
                    "fmi2SetFMUstate");
    LEAVE
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    ENTER(c)
    if (state != NULL && *state != NULL) g_py.Py_DecRef((PyObject *)*state);
    if (state != NULL) *state = NULL;
    status = fmi2OK;
    LEAVE
}

/* the state as bytes, a new reference (GIL held) */
static PyObject *state_bytes(Instance *s, fmi2FMUstate state)
{
    return g_py.PyObject_CallMethod(s->cls, "_fmu_state_to_bytes", "(O)", (PyObject *)state);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    ENTER(c)
    PyObject *b = state ? state_bytes(s, state) : NULL;
    char *data;
    Py_ssize_t len;
    if (b == NULL || g_py.PyBytes_AsStringAndSize(b, &data, &len) != 0) {
        if (b) g_py.Py_DecRef(b);
        status = state ? fail(s, "fmi2SerializedFMUstateSize") : fmi2Error;
        LEAVE
    }
    *size = (size_t)len;
    g_py.Py_DecRef(b);
    drain_log(s);
    status = fmi2OK;
    LEAVE
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte out[], size_t size)
{
    ENTER(c)
    PyObject *b = state ? state_bytes(s, state) : NULL;
    char *data;
    Py_ssize_t len;
    if (b == NULL || g_py.PyBytes_AsStringAndSize(b, &data, &len) != 0) {
        if (b) g_py.Py_DecRef(b);
        status = state ? fail(s, "fmi2SerializeFMUstate") : fmi2Error;
        LEAVE
    }
    if ((size_t)len > size) {
        fmi2_logf(s->fmi.cb, s->fmi.instance_name, fmi2Error, MESSAGE_SIZE, "fmi2SerializeFMUstate: %zu bytes given, %zd needed", size, len);
        status = fmi2Error;
    } else {
        memcpy(out, data, (size_t)len);
        status = fmi2OK;
    }
    g_py.Py_DecRef(b);
    if (status == fmi2OK) drain_log(s);
    LEAVE
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte in[], size_t size, fmi2FMUstate *state)
{
    ENTER(c)
    PyObject *b = g_py.PyBytes_FromStringAndSize(in, (Py_ssize_t)size);
    PyObject *r = b ? g_py.PyObject_CallMethod(s->cls, "_fmu_state_from_bytes", "(O)", b) : NULL;
    if (b) g_py.Py_DecRef(b);
    if (r == NULL) {
        status = fail(s, "fmi2DeSerializeFMUstate");
        LEAVE
    }
    *state = r;
    drain_log(s);
    status = fmi2OK;
    LEAVE
}

/* ------------------------------------------------------------------ not FMI: for Python hosts
   Every FMI call of this binary takes Python's GIL for its whole work, so a Python host (the softarm
   master, orchestrator/slaves.py) may call it without releasing the GIL first: other threads could not
   run during the call anyway, and the release and re-acquisition are saved. */
int softarm_fmu_keeps_gil(void) { return 1; }

/* The hot FMI functions of this binary as Python built-ins, so that a Python host calls them as a
   compiled host does (PyFMI's Cython, a C master): the same functions, with the same arguments, without
   ctypes' per-call libffi work. Arguments are Python ints (the component and the addresses of the
   value-reference and value arrays, as a C host passes pointers) and floats; the result is the
   fmi2Status. Obtained with softarm_fmu_python_api() (GIL held), a dict {FMI function name: built-in}
   made once per loaded copy of this binary and never freed (a built-in's code is in this library: a
   host must not call one after unloading the library, as with any function pointer into it; the
   softarm master drops them when it frees the instance and never unloads the library). */
static PyObject *bad_arguments(const char *call, Py_ssize_t want, Py_ssize_t got)
{
    char msg[160];
    snprintf(msg, sizeof msg, "%s takes %zd arguments (%zd given)", call, (size_t)want, (size_t)got);
    if (g_py.exc_type_error != NULL) g_py.PyErr_SetString(*g_py.exc_type_error, msg);
    return NULL; /* without PyExc_TypeError the built-ins are never handed out (softarm_fmu_python_api) */
}

#define VALUES_BUILTIN(cname, ctype)                                                            \
    static PyObject *py_##cname(PyObject *self, PyObject *const *a, Py_ssize_t n)               \
    {                                                                                           \
        (void)self;                                                                             \
        if (n != 4) return bad_arguments(#cname, 4, n);                                         \
        void *c = g_py.PyLong_AsVoidPtr(a[0]);                                                  \
        if (c == NULL && g_py.PyErr_Occurred()) return NULL;                                    \
        void *vr = g_py.PyLong_AsVoidPtr(a[1]);                                                 \
        if (vr == NULL && g_py.PyErr_Occurred()) return NULL;                                   \
        size_t count = g_py.PyLong_AsSize_t(a[2]);                                              \
        if (count == (size_t)-1 && g_py.PyErr_Occurred()) return NULL;                          \
        void *values = g_py.PyLong_AsVoidPtr(a[3]);                                             \
        if (values == NULL && g_py.PyErr_Occurred()) return NULL;                               \
        return g_py.PyLong_FromLong(cname((fmi2Component)c, (const fmi2ValueReference *)vr, count, \
                                          (ctype *)values));                                    \
    }
VALUES_BUILTIN(fmi2GetReal, fmi2Real)
VALUES_BUILTIN(fmi2SetReal, const fmi2Real)
VALUES_BUILTIN(fmi2GetInteger, fmi2Integer)
VALUES_BUILTIN(fmi2SetInteger, const fmi2Integer)
VALUES_BUILTIN(fmi2GetBoolean, fmi2Boolean)
VALUES_BUILTIN(fmi2SetBoolean, const fmi2Boolean)
#undef VALUES_BUILTIN

static PyObject *py_fmi2DoStep(PyObject *self, PyObject *const *a, Py_ssize_t n)
{
    (void)self;
    if (n != 4) return bad_arguments("fmi2DoStep", 4, n);
    void *c = g_py.PyLong_AsVoidPtr(a[0]);
    if (c == NULL && g_py.PyErr_Occurred()) return NULL;
    double t = g_py.PyFloat_AsDouble(a[1]);
    if (t == -1.0 && g_py.PyErr_Occurred()) return NULL;
    double h = g_py.PyFloat_AsDouble(a[2]);
    if (h == -1.0 && g_py.PyErr_Occurred()) return NULL;
    long no_prior = g_py.PyLong_AsLong(a[3]);
    if (no_prior == -1 && g_py.PyErr_Occurred()) return NULL;
    return g_py.PyLong_FromLong(fmi2DoStep((fmi2Component)c, t, h, (fmi2Boolean)no_prior));
}

static const PyMethodDef g_builtins[] = {
    {"fmi2GetReal", (void *)py_fmi2GetReal, METH_FASTCALL, NULL},
    {"fmi2SetReal", (void *)py_fmi2SetReal, METH_FASTCALL, NULL},
    {"fmi2GetInteger", (void *)py_fmi2GetInteger, METH_FASTCALL, NULL},
    {"fmi2SetInteger", (void *)py_fmi2SetInteger, METH_FASTCALL, NULL},
    {"fmi2GetBoolean", (void *)py_fmi2GetBoolean, METH_FASTCALL, NULL},
    {"fmi2SetBoolean", (void *)py_fmi2SetBoolean, METH_FASTCALL, NULL},
    {"fmi2DoStep", (void *)py_fmi2DoStep, METH_FASTCALL, NULL},
};
#define N_BUILTINS (sizeof g_builtins / sizeof g_builtins[0])
static PyObject *g_builtin_dict = NULL; /* this copy's dict, made once (GIL held) */

PyObject *softarm_fmu_python_api(void)
{
    /* only in a Python host whose interpreter this binary uses (the built-ins are that runtime's
       objects), after the first fmi2Instantiate; otherwise the host uses its usual calls */
    if (!g_ready || !g_host_python || g_py.exc_type_error == NULL) return NULL;
    /* a new reference each call: ctypes' py_object result takes over the reference it is given (it drops
       one when the Python object goes), while this copy keeps its own in g_builtin_dict */
    if (g_builtin_dict != NULL) {
        g_py.Py_IncRef(g_builtin_dict);
        return g_builtin_dict;
    }
    /* the definitions and names on the heap, never freed: a built-in object (kept by a host, or found by
       a walk over gc.get_objects()) that is printed after this library was unloaded reads its name from
       memory that is still there; only calling it then would jump into the unloaded code, as a ctypes
       function pointer would */
    PyMethodDef *defs = malloc(sizeof g_builtins);
    if (defs == NULL) return NULL;
    PyObject *d = g_py.PyDict_New();
    if (d == NULL) {
        free(defs);
        return NULL;
    }
    for (size_t i = 0; i < N_BUILTINS; i++) {
        defs[i] = g_builtins[i];
        defs[i].ml_name = strdup(g_builtins[i].ml_name);
        PyObject *f = defs[i].ml_name ? g_py.PyCFunction_NewEx(&defs[i], NULL, NULL) : NULL;
        if (f == NULL || g_py.PyDict_SetItemString(d, defs[i].ml_name, f) < 0) {
            if (f) g_py.Py_DecRef(f);
            g_py.Py_DecRef(d); /* the definitions stay allocated: a built-in made above may outlive d */
            g_py.PyErr_Clear();
            return NULL;
        }
        g_py.Py_DecRef(f);
    }
    g_builtin_dict = d; /* this copy's reference */
    g_py.Py_IncRef(d); /* the caller's */
    return d;
}
