/*
 * fmu_host: a minimal native FMI 2.0 co-simulation host for the softarm interop tests.
 *
 * It dlopens one or more FMU binaries (already unzipped), runs the FMI 2.0 CS call sequence
 *   fmi2Instantiate -> fmi2SetupExperiment -> fmi2EnterInitializationMode -> fmi2Set* (start values)
 *   -> fmi2ExitInitializationMode -> { fmi2GetReal / fmi2SetReal / fmi2DoStep } x N
 *   -> fmi2Terminate -> fmi2FreeInstance
 * and writes a CSV with one row per communication point t_k = t0 + k*h, k = 0 ... N (from the integer k,
 * never by accumulating h). The values of row k are the outputs the FMUs hold at t_k, read before any
 * doStep at t_k; they are printed with %.17g so that they round-trip exactly.
 *
 * Gauss-Seidel in the listed order (the controller-first order (docs/model.md): controller first): at t_k, for each instance in `order`,
 * every connection into it is transferred (fmi2GetReal on the source now, fmi2SetReal on the target),
 * then the instance is stepped.
 *
 * Usage: fmu_host PLAN OUT.csv
 * PLAN is a text file, one directive per line, fields separated by TABs ('#' starts a comment line):
 *   experiment  t0  h  N
 *   fmu         name  modelIdentifier  guid  binary_path  resource_uri
 *   real        name  vr  value          (set after fmi2EnterInitializationMode)
 *   integer     name  vr  value
 *   boolean     name  vr  0|1
 *   string      name  vr  value
 *   connect     src_name  src_vr  dst_name  dst_vr   (Real)
 *   order       name  name ...
 *   output      name  vr  column_name                (Real)
 * and, to check how the FMUs survive host errors (each is reported on stderr as
 * "fmu_host: probe KIND of 'name': STATUS", never counted as a failure):
 *   threads     1                          instantiate every FMU at the same moment, one thread each
 *   rename      name  hex                  pass these bytes (hex) as the instance name to fmi2Instantiate
 *   probe       get_before_setup  name  vr fmi2GetReal right after fmi2Instantiate (FMI forbids it)
 *   probe       null_values  name  vr      fmi2GetReal and fmi2SetReal with nvr = 1 and a NULL value array
 *   probe       string_null  name  vr      fmi2SetString with a NULL element (in initialisation mode)
 *   probe       free_twice  name           fmi2FreeInstance a second time at the end
 *
 * Usage: fmu_host --calls
 * runs FMI calls one at a time as a host does them, for the bad-call suite on every platform
 * (tests/native/platforms/remote_child.py drives it): one command per line on stdin, fields separated by
 * TABs, one answer line "=\tSTATUS[\tVALUE]" on stdout per command (STATUS the fmi2Status as a number),
 * preceded by the lines "log\tINSTANCE\tSTATUS\tMESSAGE" the FMUs logged during the call. Strings and
 * serialized states travel as hex ("-" for NULL); reals are printed with %.17g.
 *   fmu NAME modelIdentifier binary_path resource_uri   load the binary for instance NAME (= 0, or = 2)
 *   instantiate NAME GUID                 (= ok, or = null)
 *   setup NAME t0 | enter NAME | exit NAME | terminate NAME | reset NAME | free NAME
 *   dostep NAME t h
 *   getreal|getinteger|getboolean|getstring NAME vr      setreal|setinteger|setboolean|setstring NAME vr v
 *   getstate NAME slot | setstate NAME slot | freestate NAME slot | serialize NAME slot
 *   deserialize NAME slot hex               (FMU states are kept in numbered slots, shared by instances)
 *   quit                                    (the host also ends at the end of its input)
 *
 * Exit status: 0 success; 1 bad usage or plan; 2 an FMU binary or symbol cannot be loaded; 3 an FMI call
 * returned a status worse than fmi2Warning (the call, instance and time are printed on stderr, then all
 * instances are freed). The FMU's log messages go to stderr through the logger callback.
 *
 * Built by tests/interop/conftest.py with the machine's cc against the FMI 2.0 headers fmpy ships; the
 * platform tests (tests/native/test_platforms.py) cross-compile the same file for win64 (mingw-w64, run
 * under Wine: the FMU's DLL is loaded with LoadLibrary) and aarch64 Linux (run under qemu-user).
 */
#define _POSIX_C_SOURCE 200809L
#ifdef _WIN32
/* Windows (mingw-w64, run under Wine in the tests): the FMU's DLL through LoadLibrary; threads from
 * winpthreads, linked statically so that the host needs no DLL beside it */
#include <windows.h>
#define strtok_r strtok_s
#else
#include <dlfcn.h>
#endif
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MAX_FMUS 8
#define MAX_ITEMS 512
#define MAX_FIELDS 16
#define LINE_LEN 8192

enum { EXIT_PLAN = 1, EXIT_LOAD = 2, EXIT_FMI = 3 };

typedef struct {
    char name[128];
    char id[256];
    char guid[256];
    char binary[4096];
    char resources[4096];
    char instance_name[256]; /* passed to fmi2Instantiate: the name, unless a rename line gives bytes */
    void *lib;
    fmi2Component c;
    int instantiated;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *freeInstance;
    fmi2SetupExperimentTYPE *setupExperiment;
    fmi2EnterInitializationModeTYPE *enterInitializationMode;
    fmi2ExitInitializationModeTYPE *exitInitializationMode;
    fmi2TerminateTYPE *terminate;
    fmi2SetRealTYPE *setReal;
    fmi2SetIntegerTYPE *setInteger;
    fmi2SetBooleanTYPE *setBoolean;
    fmi2SetStringTYPE *setString;
    fmi2GetRealTYPE *getReal;
    fmi2GetStringTYPE *getString;
    fmi2DoStepTYPE *doStep;
    /* used by --calls only */
    fmi2ResetTYPE *reset;
    fmi2GetIntegerTYPE *getInteger;
    fmi2GetBooleanTYPE *getBoolean;
    fmi2GetFMUstateTYPE *getFMUstate;
    fmi2SetFMUstateTYPE *setFMUstate;
    fmi2FreeFMUstateTYPE *freeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *serializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *serializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *deSerializeFMUstate;
} Fmu;

typedef struct {
    char kind; /* 'r' real, 'i' integer, 'b' boolean, 's' string */
    int fmu;
    fmi2ValueReference vr;
    double real;
    int integer;
    char text[1024];
} StartValue;

typedef struct {
    int src, dst;
    fmi2ValueReference src_vr, dst_vr;
} Connection;

typedef struct {
    int fmu;
    fmi2ValueReference vr;
    char column[128];
} Output;

enum { PROBE_GET_BEFORE_SETUP, PROBE_NULL_VALUES, PROBE_STRING_NULL, PROBE_FREE_TWICE, N_PROBES };
static const char *const PROBE_NAMES[N_PROBES] = {"get_before_setup", "null_values", "string_null", "free_twice"};

typedef struct {
    int kind, fmu;
    fmi2ValueReference vr;
} Probe;

typedef struct {
    double t0, h;
    int threads, n_probes;
    Probe probes[MAX_ITEMS];
    long n_steps;
    int n_fmus, n_starts, n_connections, n_outputs, n_order;
    Fmu fmus[MAX_FMUS];
    StartValue starts[MAX_ITEMS];
    Connection connections[MAX_ITEMS];
    Output outputs[MAX_ITEMS];
    int order[MAX_FMUS];
} Plan;

static const char *status_name(fmi2Status s) {
    switch (s) {
    case fmi2OK: return "ok";
    case fmi2Warning: return "warning";
    case fmi2Discard: return "discard";
    case fmi2Error: return "error";
    case fmi2Fatal: return "fatal";
    case fmi2Pending: return "pending";
    default: return "illegal";
    }
}

/* pythonfmu passes its messages without format arguments: print them literally (a '%' in a Python
 * traceback must not be read as a conversion). */
/* --calls: the FMUs' messages go to stdout, in order with the answers, one line each */
static int calls_mode = 0;

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    if (calls_mode) {
        printf("log\t%s\t%d\t", instance ? instance : "?", (int)status);
        for (const char *c = message ? message : ""; *c; c++) putchar(*c == '\n' || *c == '\t' ? ' ' : *c);
        putchar('\n');
        return;
    }
    fprintf(stderr, "[%s] %s (%s): %s\n", status_name(status), instance ? instance : "?",
            category ? category : "", message ? message : "");
}

static int find_fmu(const Plan *p, const char *name) {
    for (int i = 0; i < p->n_fmus; i++)
        if (strcmp(p->fmus[i].name, name) == 0) return i;
    return -1;
}

static int split(char *line, char **fields) {
    int n = 0;
    char *save = NULL;
    for (char *tok = strtok_r(line, "\t\r\n", &save); tok && n < MAX_FIELDS; tok = strtok_r(NULL, "\t\r\n", &save))
        fields[n++] = tok;
    return n;
}

static void copy(char *dst, size_t size, const char *src) {
    snprintf(dst, size, "%s", src);
}

static int plan_error(int line_no, const char *what) {
    fprintf(stderr, "fmu_host: plan line %d: %s\n", line_no, what);
    return EXIT_PLAN;
}

static int read_plan(const char *path, Plan *p) {
    FILE *f = fopen(path, "r");
    if (!f) {
        perror(path);
        return EXIT_PLAN;
    }
    char line[LINE_LEN];
    char *fl[MAX_FIELDS];
    int line_no = 0, have_experiment = 0, rc = 0;
    while (rc == 0 && fgets(line, sizeof line, f)) {
        line_no++;
        if (line[0] == '#') continue;
        int n = split(line, fl);
        if (n == 0) continue;
        const char *kind = fl[0];
        if (strcmp(kind, "experiment") == 0 && n == 4) {
            p->t0 = strtod(fl[1], NULL);
            p->h = strtod(fl[2], NULL);
            p->n_steps = strtol(fl[3], NULL, 10);
            have_experiment = p->h > 0 && p->n_steps >= 0;
            if (!have_experiment) rc = plan_error(line_no, "experiment needs h > 0 and N >= 0");
        } else if (strcmp(kind, "fmu") == 0 && n == 6) {
            if (p->n_fmus == MAX_FMUS) { rc = plan_error(line_no, "too many FMUs"); break; }
            Fmu *u = &p->fmus[p->n_fmus++];
            copy(u->name, sizeof u->name, fl[1]);
            copy(u->id, sizeof u->id, fl[2]);
            copy(u->guid, sizeof u->guid, fl[3]);
            copy(u->binary, sizeof u->binary, fl[4]);
            copy(u->resources, sizeof u->resources, fl[5]);
            copy(u->instance_name, sizeof u->instance_name, fl[1]);
        } else if (strcmp(kind, "threads") == 0 && n == 2) {
            p->threads = atoi(fl[1]) != 0;
        } else if (strcmp(kind, "rename") == 0 && n == 3) {
            int k = find_fmu(p, fl[1]);
            size_t len = strlen(fl[2]);
            if (k < 0 || len % 2 || len / 2 >= sizeof p->fmus[0].instance_name) {
                rc = plan_error(line_no, "rename needs a known instance and an even number of hex digits");
                break;
            }
            for (size_t i = 0; i < len / 2; i++) {
                unsigned byte;
                sscanf(fl[2] + 2 * i, "%2x", &byte);
                p->fmus[k].instance_name[i] = (char)byte;
            }
            p->fmus[k].instance_name[len / 2] = '\0';
        } else if (strcmp(kind, "probe") == 0 && (n == 3 || n == 4)) {
            if (p->n_probes == MAX_ITEMS) { rc = plan_error(line_no, "too many probes"); break; }
            Probe *pr = &p->probes[p->n_probes++];
            pr->kind = -1;
            for (int i = 0; i < N_PROBES; i++)
                if (strcmp(fl[1], PROBE_NAMES[i]) == 0) pr->kind = i;
            pr->fmu = find_fmu(p, fl[2]);
            pr->vr = n == 4 ? (fmi2ValueReference)strtoul(fl[3], NULL, 10) : 0;
            if (pr->kind < 0 || pr->fmu < 0) rc = plan_error(line_no, "unknown probe or instance");
        } else if ((strcmp(kind, "real") == 0 || strcmp(kind, "integer") == 0 || strcmp(kind, "boolean") == 0 ||
                    strcmp(kind, "string") == 0) && n == 4) {
            if (p->n_starts == MAX_ITEMS) { rc = plan_error(line_no, "too many start values"); break; }
            StartValue *s = &p->starts[p->n_starts++];
            s->kind = kind[0];
            s->fmu = find_fmu(p, fl[1]);
            s->vr = (fmi2ValueReference)strtoul(fl[2], NULL, 10);
            s->real = strtod(fl[3], NULL);
            s->integer = (int)strtol(fl[3], NULL, 10);
            copy(s->text, sizeof s->text, fl[3]);
            if (s->fmu < 0) rc = plan_error(line_no, "unknown instance");
        } else if (strcmp(kind, "connect") == 0 && n == 5) {
            if (p->n_connections == MAX_ITEMS) { rc = plan_error(line_no, "too many connections"); break; }
            Connection *c = &p->connections[p->n_connections++];
            c->src = find_fmu(p, fl[1]);
            c->src_vr = (fmi2ValueReference)strtoul(fl[2], NULL, 10);
            c->dst = find_fmu(p, fl[3]);
            c->dst_vr = (fmi2ValueReference)strtoul(fl[4], NULL, 10);
            if (c->src < 0 || c->dst < 0) rc = plan_error(line_no, "unknown instance");
        } else if (strcmp(kind, "order") == 0 && n >= 2) {
            p->n_order = 0;
            for (int i = 1; i < n && rc == 0; i++) {
                int k = find_fmu(p, fl[i]);
                if (k < 0 || p->n_order == MAX_FMUS) rc = plan_error(line_no, "unknown instance in order");
                else p->order[p->n_order++] = k;
            }
        } else if (strcmp(kind, "output") == 0 && n == 4) {
            if (p->n_outputs == MAX_ITEMS) { rc = plan_error(line_no, "too many outputs"); break; }
            Output *o = &p->outputs[p->n_outputs++];
            o->fmu = find_fmu(p, fl[1]);
            o->vr = (fmi2ValueReference)strtoul(fl[2], NULL, 10);
            copy(o->column, sizeof o->column, fl[3]);
            if (o->fmu < 0) rc = plan_error(line_no, "unknown instance");
        } else {
            rc = plan_error(line_no, "unknown directive or wrong number of fields");
        }
    }
    fclose(f);
    if (rc == 0 && !have_experiment) rc = plan_error(line_no, "no experiment line");
    if (rc == 0 && p->n_fmus == 0) rc = plan_error(line_no, "no fmu line");
    if (rc == 0 && p->n_order == 0) { /* default order: as listed */
        for (int i = 0; i < p->n_fmus; i++) p->order[i] = i;
        p->n_order = p->n_fmus;
    }
    if (rc == 0 && p->n_order != p->n_fmus) rc = plan_error(line_no, "order must list every instance once");
    return rc;
}

#ifdef _WIN32
static void *library_open(const char *path) { return (void *)LoadLibraryA(path); }
static void *library_symbol(void *lib, const char *name) { return (void *)GetProcAddress((HMODULE)lib, name); }
static void library_close(void *lib) { FreeLibrary((HMODULE)lib); }
static const char *library_error(void) {
    static char text[64];
    snprintf(text, sizeof text, "Windows error %lu", (unsigned long)GetLastError());
    return text;
}
#else
static void *library_open(const char *path) { return dlopen(path, RTLD_NOW | RTLD_LOCAL); }
static void *library_symbol(void *lib, const char *name) { return dlsym(lib, name); }
static void library_close(void *lib) { dlclose(lib); }
static const char *library_error(void) { return dlerror(); }
#endif

#define LOAD(u, field, symbol)                                                                 \
    do {                                                                                       \
        *(void **)(&(u)->field) = library_symbol((u)->lib, symbol);                            \
        if (!(u)->field) {                                                                     \
            fprintf(stderr, "fmu_host: %s: symbol %s not found: %s\n", (u)->binary, symbol, library_error()); \
            return EXIT_LOAD;                                                                  \
        }                                                                                      \
    } while (0)

static int load(Fmu *u) {
    u->lib = library_open(u->binary);
    if (!u->lib) {
        fprintf(stderr, "fmu_host: cannot load %s: %s\n", u->binary, library_error());
        return EXIT_LOAD;
    }
    LOAD(u, instantiate, "fmi2Instantiate");
    LOAD(u, freeInstance, "fmi2FreeInstance");
    LOAD(u, setupExperiment, "fmi2SetupExperiment");
    LOAD(u, enterInitializationMode, "fmi2EnterInitializationMode");
    LOAD(u, exitInitializationMode, "fmi2ExitInitializationMode");
    LOAD(u, terminate, "fmi2Terminate");
    LOAD(u, setReal, "fmi2SetReal");
    LOAD(u, setInteger, "fmi2SetInteger");
    LOAD(u, setBoolean, "fmi2SetBoolean");
    LOAD(u, setString, "fmi2SetString");
    LOAD(u, getReal, "fmi2GetReal");
    LOAD(u, getString, "fmi2GetString");
    LOAD(u, doStep, "fmi2DoStep");
    if (calls_mode) {
        LOAD(u, reset, "fmi2Reset");
        LOAD(u, getInteger, "fmi2GetInteger");
        LOAD(u, getBoolean, "fmi2GetBoolean");
        LOAD(u, getFMUstate, "fmi2GetFMUstate");
        LOAD(u, setFMUstate, "fmi2SetFMUstate");
        LOAD(u, freeFMUstate, "fmi2FreeFMUstate");
        LOAD(u, serializedFMUstateSize, "fmi2SerializedFMUstateSize");
        LOAD(u, serializeFMUstate, "fmi2SerializeFMUstate");
        LOAD(u, deSerializeFMUstate, "fmi2DeSerializeFMUstate");
    }
    return 0;
}

static int check(fmi2Status s, const char *call, const Fmu *u, double t) {
    if (s == fmi2OK || s == fmi2Warning) return 0;
    fprintf(stderr, "fmu_host: %s of instance '%s' at t = %.17g s returned %d (%s)\n", call, u->name, t, (int)s,
            status_name(s));
    return EXIT_FMI;
}

static int set_start(Plan *p, const StartValue *s) {
    Fmu *u = &p->fmus[s->fmu];
    fmi2Status st;
    if (s->kind == 'r') {
        st = u->setReal(u->c, &s->vr, 1, &s->real);
        return check(st, "fmi2SetReal", u, p->t0);
    }
    if (s->kind == 'i') {
        fmi2Integer v = s->integer;
        st = u->setInteger(u->c, &s->vr, 1, &v);
        return check(st, "fmi2SetInteger", u, p->t0);
    }
    if (s->kind == 'b') {
        fmi2Boolean v = s->integer ? fmi2True : fmi2False;
        st = u->setBoolean(u->c, &s->vr, 1, &v);
        return check(st, "fmi2SetBoolean", u, p->t0);
    }
    fmi2String v = s->text;
    st = u->setString(u->c, &s->vr, 1, &v);
    return check(st, "fmi2SetString", u, p->t0);
}

static int write_row(Plan *p, FILE *out, double t) {
    fprintf(out, "%.17g", t);
    for (int i = 0; i < p->n_outputs; i++) {
        Fmu *u = &p->fmus[p->outputs[i].fmu];
        fmi2Real v = 0.0;
        int rc = check(u->getReal(u->c, &p->outputs[i].vr, 1, &v), "fmi2GetReal", u, t);
        if (rc) return rc;
        fprintf(out, ",%.17g", v);
    }
    fputc('\n', out);
    return 0;
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static void instantiate(Fmu *u) {
    u->c = u->instantiate(u->instance_name, fmi2CoSimulation, u->guid, u->resources, &callbacks, fmi2False,
                          fmi2True);
}

typedef struct {
    Fmu *fmu;
    pthread_barrier_t *start;
} StartArgs;

static void *instantiate_thread(void *data) {
    StartArgs *a = data;
    pthread_barrier_wait(a->start); /* every thread calls fmi2Instantiate at the same moment */
    instantiate(a->fmu);
    return NULL;
}

/* fmi2Instantiate of every FMU, one thread each, all released together */
static int instantiate_in_threads(Plan *p) {
    pthread_t threads[MAX_FMUS];
    StartArgs args[MAX_FMUS];
    pthread_barrier_t start;
    if (pthread_barrier_init(&start, NULL, (unsigned)p->n_fmus) != 0) return EXIT_PLAN;
    int made = 0;
    for (int i = 0; i < p->n_fmus; i++) {
        args[i] = (StartArgs){&p->fmus[i], &start};
        if (pthread_create(&threads[i], NULL, instantiate_thread, &args[i]) != 0) break;
        made++;
    }
    if (made < p->n_fmus) { /* the barrier would never open: cannot happen with a few threads */
        fprintf(stderr, "fmu_host: cannot start %d threads\n", p->n_fmus);
        exit(EXIT_PLAN);
    }
    for (int i = 0; i < made; i++) pthread_join(threads[i], NULL);
    pthread_barrier_destroy(&start);
    return 0;
}

static void probe_report(const Probe *pr, const Fmu *u, const char *what, fmi2Status s) {
    fprintf(stderr, "fmu_host: probe %s of '%s': %s%s\n", PROBE_NAMES[pr->kind], u->name, what, status_name(s));
}

/* the probes of one kind, each on its instance */
static void run_probes(Plan *p, int kind) {
    for (int i = 0; i < p->n_probes; i++) {
        const Probe *pr = &p->probes[i];
        Fmu *u = &p->fmus[pr->fmu];
        if (pr->kind != kind || !u->c) continue;
        if (kind == PROBE_GET_BEFORE_SETUP) {
            fmi2Real v = -12345.0;
            fmi2Status s = u->getReal(u->c, &pr->vr, 1, &v);
            fprintf(stderr, "fmu_host: probe get_before_setup of '%s': %s (value %.17g)\n", u->name,
                    status_name(s), v);
        } else if (kind == PROBE_NULL_VALUES) {
            probe_report(pr, u, "get ", u->getReal(u->c, &pr->vr, 1, NULL));
            probe_report(pr, u, "set ", u->setReal(u->c, &pr->vr, 1, NULL));
        } else if (kind == PROBE_STRING_NULL) {
            fmi2String v[1] = {NULL};
            probe_report(pr, u, "set ", u->setString(u->c, &pr->vr, 1, v));
            fmi2String back = NULL;
            fmi2Status s = u->getString(u->c, &pr->vr, 1, &back);
            fprintf(stderr, "fmu_host: probe string_null of '%s': get %s (value \"%s\")\n", u->name, status_name(s),
                    back ? back : "(null)");
        } else if (kind == PROBE_FREE_TWICE && u->instantiated) {
            u->freeInstance(u->c);
            u->instantiated = 0;
            u->freeInstance(u->c); /* forbidden: the FMU must survive it */
            fprintf(stderr, "fmu_host: probe free_twice of '%s': survived\n", u->name);
        }
    }
}

static int simulate(Plan *p, FILE *out) {
    const double t_stop = p->t0 + (double)p->n_steps * p->h;
    int rc = 0;
    if (p->threads && (rc = instantiate_in_threads(p)) != 0) return rc;
    for (int i = 0; i < p->n_fmus && rc == 0; i++) {
        Fmu *u = &p->fmus[i];
        if (!p->threads) instantiate(u);
        if (!u->c) {
            fprintf(stderr, "fmu_host: fmi2Instantiate of instance '%s' failed\n", u->name);
            return EXIT_FMI;
        }
        u->instantiated = 1;
    }
    run_probes(p, PROBE_GET_BEFORE_SETUP);
    for (int i = 0; i < p->n_fmus && rc == 0; i++)
        rc = check(p->fmus[i].setupExperiment(p->fmus[i].c, fmi2False, 0.0, p->t0, fmi2True, t_stop),
                   "fmi2SetupExperiment", &p->fmus[i], p->t0);
    for (int i = 0; i < p->n_fmus && rc == 0; i++)
        rc = check(p->fmus[i].enterInitializationMode(p->fmus[i].c), "fmi2EnterInitializationMode", &p->fmus[i],
                   p->t0);
    if (rc == 0) run_probes(p, PROBE_STRING_NULL);
    for (int i = 0; i < p->n_starts && rc == 0; i++) rc = set_start(p, &p->starts[i]);
    for (int i = 0; i < p->n_fmus && rc == 0; i++)
        rc = check(p->fmus[i].exitInitializationMode(p->fmus[i].c), "fmi2ExitInitializationMode", &p->fmus[i],
                   p->t0);
    if (rc) return rc;
    run_probes(p, PROBE_NULL_VALUES);

    fprintf(out, "time");
    for (int i = 0; i < p->n_outputs; i++) fprintf(out, ",%s", p->outputs[i].column);
    fputc('\n', out);
    for (long k = 0; k <= p->n_steps; k++) {
        const double t = p->t0 + (double)k * p->h; /* from the integer counter: no drift */
        if ((rc = write_row(p, out, t))) return rc;
        if (k == p->n_steps) break;
        for (int j = 0; j < p->n_order; j++) {
            int target = p->order[j];
            Fmu *u = &p->fmus[target];
            for (int c = 0; c < p->n_connections; c++) {
                const Connection *cn = &p->connections[c];
                if (cn->dst != target) continue;
                Fmu *src = &p->fmus[cn->src];
                fmi2Real v;
                if ((rc = check(src->getReal(src->c, &cn->src_vr, 1, &v), "fmi2GetReal", src, t))) return rc;
                if ((rc = check(u->setReal(u->c, &cn->dst_vr, 1, &v), "fmi2SetReal", u, t))) return rc;
            }
            if ((rc = check(u->doStep(u->c, t, p->h, fmi2True), "fmi2DoStep", u, t))) return rc;
        }
    }
    for (int i = 0; i < p->n_fmus && rc == 0; i++)
        rc = check(p->fmus[i].terminate(p->fmus[i].c), "fmi2Terminate", &p->fmus[i], t_stop);
    return rc;
}

/* ------------------------------------------------------------------------- --calls: one call at a time */
#define MAX_SLOTS 64
#define MAX_CALL_LINE (1 << 20)

static void print_hex(const unsigned char *bytes, size_t n) {
    for (size_t i = 0; i < n; i++) printf("%02x", bytes[i]);
}

/* hex text -> bytes (malloc'ed, NUL-terminated); NULL for "-" */
static unsigned char *from_hex(const char *hex, size_t *n) {
    if (strcmp(hex, "-") == 0) return NULL;
    size_t len = strlen(hex) / 2;
    unsigned char *out = calloc(len + 1, 1);
    for (size_t i = 0; out && i < len; i++) {
        unsigned byte;
        sscanf(hex + 2 * i, "%2x", &byte);
        out[i] = (unsigned char)byte;
    }
    *n = len;
    return out;
}

static void answer(fmi2Status s) {
    printf("=\t%d\n", (int)s);
}

static int run_calls(void) {
    static Fmu fmus[MAX_FMUS];
    static fmi2FMUstate slots[MAX_SLOTS];
    int n_fmus = 0;
    char *line = malloc(MAX_CALL_LINE);
    char *f[MAX_FIELDS];
    if (!line) return EXIT_PLAN;
    while (fgets(line, MAX_CALL_LINE, stdin)) {
        int n = split(line, f);
        if (n == 0) continue;
        const char *cmd = f[0];
        if (strcmp(cmd, "quit") == 0) break;
        Fmu *u = NULL;
        for (int i = 0; n >= 2 && i < n_fmus; i++)
            if (strcmp(fmus[i].name, f[1]) == 0) u = &fmus[i];
        if (strcmp(cmd, "fmu") == 0 && n == 5) {
            if (u == NULL && n_fmus < MAX_FMUS) u = &fmus[n_fmus++];
            if (u == NULL) { printf("=\t%d\n", EXIT_PLAN); fflush(stdout); continue; }
            memset(u, 0, sizeof *u);
            copy(u->name, sizeof u->name, f[1]);
            copy(u->id, sizeof u->id, f[2]);
            copy(u->binary, sizeof u->binary, f[3]);
            copy(u->resources, sizeof u->resources, f[4]);
            printf("=\t%d\n", load(u));
        } else if (u == NULL) {
            printf("=\terror\tunknown instance or command\n");
        } else if (strcmp(cmd, "instantiate") == 0 && n == 3) {
            copy(u->guid, sizeof u->guid, f[2]);
            copy(u->instance_name, sizeof u->instance_name, u->name);
            instantiate(u);
            printf("=\t%s\n", u->c ? "ok" : "null");
        } else if (strcmp(cmd, "setup") == 0 && n == 3) {
            answer(u->setupExperiment(u->c, fmi2False, 0.0, strtod(f[2], NULL), fmi2False, 0.0));
        } else if (strcmp(cmd, "enter") == 0) {
            answer(u->enterInitializationMode(u->c));
        } else if (strcmp(cmd, "exit") == 0) {
            answer(u->exitInitializationMode(u->c));
        } else if (strcmp(cmd, "terminate") == 0) {
            answer(u->terminate(u->c));
        } else if (strcmp(cmd, "reset") == 0) {
            answer(u->reset(u->c));
        } else if (strcmp(cmd, "free") == 0) {
            u->freeInstance(u->c);
            answer(fmi2OK);
        } else if (strcmp(cmd, "dostep") == 0 && n == 4) {
            answer(u->doStep(u->c, strtod(f[2], NULL), strtod(f[3], NULL), fmi2True));
        } else if (strncmp(cmd, "get", 3) == 0 && n == 3 && strcmp(cmd, "getstate") != 0) {
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(f[2], NULL, 10);
            fmi2Status st;
            if (strcmp(cmd, "getreal") == 0) {
                fmi2Real v = 0.0;
                st = u->getReal(u->c, &vr, 1, &v);
                printf("=\t%d\t%.17g\n", (int)st, v);
            } else if (strcmp(cmd, "getinteger") == 0) {
                fmi2Integer v = 0;
                st = u->getInteger(u->c, &vr, 1, &v);
                printf("=\t%d\t%d\n", (int)st, (int)v);
            } else if (strcmp(cmd, "getboolean") == 0) {
                fmi2Boolean v = fmi2False;
                st = u->getBoolean(u->c, &vr, 1, &v);
                printf("=\t%d\t%d\n", (int)st, (int)v);
            } else {
                fmi2String v = NULL;
                st = u->getString(u->c, &vr, 1, &v);
                printf("=\t%d\t", (int)st);
                if (v) print_hex((const unsigned char *)v, strlen(v));
                else putchar('-');
                putchar('\n');
            }
        } else if (strncmp(cmd, "set", 3) == 0 && n == 4 && strcmp(cmd, "setstate") != 0) {
            fmi2ValueReference vr = (fmi2ValueReference)strtoul(f[2], NULL, 10);
            if (strcmp(cmd, "setreal") == 0) {
                fmi2Real v = strtod(f[3], NULL);
                answer(u->setReal(u->c, &vr, 1, &v));
            } else if (strcmp(cmd, "setinteger") == 0) {
                fmi2Integer v = (fmi2Integer)strtol(f[3], NULL, 10);
                answer(u->setInteger(u->c, &vr, 1, &v));
            } else if (strcmp(cmd, "setboolean") == 0) {
                fmi2Boolean v = strtol(f[3], NULL, 10) ? fmi2True : fmi2False;
                answer(u->setBoolean(u->c, &vr, 1, &v));
            } else {
                size_t len = 0;
                char *text = (char *)from_hex(f[3], &len);
                fmi2String v = text;
                answer(u->setString(u->c, &vr, 1, &v));
                free(text);
            }
        } else if (n >= 3 && atoi(f[2]) >= 0 && atoi(f[2]) < MAX_SLOTS) {
            fmi2FMUstate *slot = &slots[atoi(f[2])];
            if (strcmp(cmd, "getstate") == 0) {
                answer(u->getFMUstate(u->c, slot));
            } else if (strcmp(cmd, "setstate") == 0) {
                answer(u->setFMUstate(u->c, *slot));
            } else if (strcmp(cmd, "freestate") == 0) {
                answer(u->freeFMUstate(u->c, slot));
            } else if (strcmp(cmd, "serialize") == 0) {
                size_t size = 0;
                fmi2Status st = u->serializedFMUstateSize(u->c, *slot, &size);
                unsigned char *bytes = st <= fmi2Warning ? calloc(size + 1, 1) : NULL;
                if (bytes) st = u->serializeFMUstate(u->c, *slot, (fmi2Byte *)bytes, size);
                printf("=\t%d\t", (int)st);
                if (bytes && st <= fmi2Warning) print_hex(bytes, size);
                else putchar('-');
                putchar('\n');
                free(bytes);
            } else if (strcmp(cmd, "deserialize") == 0 && n == 4) {
                size_t len = 0;
                unsigned char *bytes = from_hex(f[3], &len);
                answer(u->deSerializeFMUstate(u->c, (const fmi2Byte *)bytes, len, slot));
                free(bytes);
            } else {
                printf("=\terror\tunknown command\n");
            }
        } else {
            printf("=\terror\tunknown command or wrong number of fields\n");
        }
        fflush(stdout);
    }
    free(line);
    for (int i = 0; i < n_fmus; i++)
        if (fmus[i].lib) library_close(fmus[i].lib);
    return 0;
}

int main(int argc, char **argv) {
    if (argc == 2 && strcmp(argv[1], "--calls") == 0) {
        calls_mode = 1;
        return run_calls();
    }
    if (argc != 3) {
        fprintf(stderr, "usage: %s PLAN OUT.csv, or %s --calls\n", argv[0], argv[0]);
        return EXIT_PLAN;
    }
    Plan *p = calloc(1, sizeof *p);
    if (!p) return EXIT_PLAN;
    int rc = read_plan(argv[1], p);
    for (int i = 0; i < p->n_fmus && rc == 0; i++) rc = load(&p->fmus[i]);
    FILE *out = NULL;
    if (rc == 0) {
        out = fopen(argv[2], "w");
        if (!out) {
            perror(argv[2]);
            rc = EXIT_PLAN;
        }
    }
    if (rc == 0) rc = simulate(p, out);
    if (rc == 0) run_probes(p, PROBE_FREE_TWICE);
    /* free every instance that exists, also after an error (allowed in every FMI 2.0 state but fatal) */
    for (int i = 0; i < p->n_fmus; i++)
        if (p->fmus[i].instantiated) p->fmus[i].freeInstance(p->fmus[i].c);
    if (out && fclose(out) != 0 && rc == 0) {
        perror(argv[2]);
        rc = EXIT_PLAN;
    }
    for (int i = 0; i < p->n_fmus; i++)
        if (p->fmus[i].lib) library_close(p->fmus[i].lib);
    free(p);
    return rc;
}
