/*
 * instance.c: what the FMI layers of the native models share, whatever the FMI version: Python's number
 * formatting for messages, the live-instance registry, the FMU state (a snapshot of an instance's
 * variables, time, FMI state and the model's own state) with its JSON serialization in the Python FMUs'
 * layout (one entry per variable, "__base__", "__extra__", "__model__"), so that a state of a native FMU
 * and one of its Python twin are the same text, and the version-neutral part of the FMI calls: the
 * instance made, reset and freed, the checks of a variable, a step, a vector or an experiment, Model
 * Exchange's calls and the FMU state calls. Each layer (fmi2_functions.c, fmi3_functions.c) checks the
 * instance and the call's state, translates its API's types and names, and logs what is refused its
 * way. Every function here reports a failure as a message (the layer logs it).
 */
#define _POSIX_C_SOURCE 200809L /* strdup */
#include <ctype.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"

static const char *const TYPE_NAMES[4] = {"Real", "Integer", "Boolean", "String"};

/* ------------------------------------------------------------------ the live instances and FMU states
   Every instance and FMU state this binary made and has not freed, so that a pointer the host passes
   after freeing it (FMI forbids it) is recognised without reading the memory it points to: a second
   free is ignored, any other call refused. A spin lock of GCC's atomic builtins guards it: the binary
   links the C library only, on every platform (no pthread, no winpthread). */
#define FREED_KEPT 64 /* the last freed pointers of each kind, recognised as freed (not read) */
typedef struct {
    const void **items;
    size_t n, capacity;
    const void *freed[FREED_KEPT];
    size_t freed_next;
} Registry;

static Registry g_live[2];
static volatile int g_live_lock;

static void lock_live(void)
{
    while (__atomic_test_and_set(&g_live_lock, __ATOMIC_ACQUIRE)) {
    }
}
static void unlock_live(void) { __atomic_clear(&g_live_lock, __ATOMIC_RELEASE); }

int sa_live_add(const void *p, int kind)
{
    lock_live();
    Registry *r = &g_live[kind];
    int ok = 1;
    if (r->n == r->capacity) {
        size_t capacity = r->capacity ? 2 * r->capacity : 16;
        const void **grown = realloc(r->items, capacity * sizeof *grown);
        if (grown == NULL)
            ok = 0;
        else
            r->items = grown, r->capacity = capacity;
    }
    if (ok) r->items[r->n++] = p;
    for (size_t i = 0; ok && i < FREED_KEPT; i++) /* the address is in use again */
        if (r->freed[i] == p) r->freed[i] = NULL;
    unlock_live();
    return ok ? 0 : -1;
}

int sa_live_remove(const void *p, int kind)
{
    int found = 0;
    lock_live();
    Registry *r = &g_live[kind];
    for (size_t i = r->n; i-- > 0;) {
        if (r->items[i] == p) {
            r->items[i] = r->items[--r->n];
            r->freed[r->freed_next] = p;
            r->freed_next = (r->freed_next + 1) % FREED_KEPT;
            found = 1;
            break;
        }
    }
    unlock_live();
    return found;
}

int sa_freed(const void *p, int kind)
{
    if (p == NULL) return 0;
    int found = 0;
    lock_live();
    for (size_t i = 0; i < FREED_KEPT && !found; i++) found = g_live[kind].freed[i] == p;
    unlock_live();
    return found;
}

int sa_live(const void *p, int kind)
{
    if (p == NULL) return 0;
    int found = 0;
    lock_live();
    const Registry *r = &g_live[kind];
    for (size_t i = r->n; i-- > 0 && !found;) found = r->items[i] == p;
    unlock_live();
    return found;
}

/* a message into err; returns -1 */
static int fail(char *err, size_t size, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static int fail(char *err, size_t size, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(err, size, fmt, ap);
    va_end(ap);
    return -1;
}

/* ------------------------------------------------------------------ Python's number formatting */
char *sa_repr(char *buf, double x)
{
    if (isnan(x)) return strcpy(buf, "nan");
    if (isinf(x)) return strcpy(buf, x > 0 ? "inf" : "-inf");
    if (x == 0.0) return strcpy(buf, signbit(x) ? "-0.0" : "0.0");
    char e[40];
    int p;
    for (p = 1; p <= 17; p++) {
        snprintf(e, sizeof e, "%.*e", p - 1, x);
        if (strtod(e, NULL) == x) break;
    }
    /* e = [-]d.ddde[+-]XX: the digits and the decimal exponent */
    char digits[24];
    int nd = 0, neg = e[0] == '-';
    const char *c = e + neg;
    for (; *c && *c != 'e'; c++)
        if (isdigit((unsigned char)*c)) digits[nd++] = *c;
    while (nd > 1 && digits[nd - 1] == '0') nd--;
    digits[nd] = '\0';
    int exp10 = atoi(c + 1);
    int decpt = exp10 + 1;
    char *o = buf;
    if (neg) *o++ = '-';
    if (decpt <= -4 || decpt > 16) {
        *o++ = digits[0];
        if (nd > 1) {
            *o++ = '.';
            memcpy(o, digits + 1, (size_t)(nd - 1));
            o += nd - 1;
        }
        sprintf(o, "e%c%02d", exp10 < 0 ? '-' : '+', exp10 < 0 ? -exp10 : exp10);
    } else if (decpt <= 0) {
        *o++ = '0', *o++ = '.';
        for (int i = 0; i < -decpt; i++) *o++ = '0';
        memcpy(o, digits, (size_t)nd);
        o[nd] = '\0';
    } else if (decpt >= nd) {
        memcpy(o, digits, (size_t)nd);
        o += nd;
        for (int i = nd; i < decpt; i++) *o++ = '0';
        strcpy(o, ".0");
    } else {
        memcpy(o, digits, (size_t)decpt);
        o += decpt;
        *o++ = '.';
        memcpy(o, digits + decpt, (size_t)(nd - decpt));
        o[nd - decpt] = '\0';
    }
    return buf;
}

char *sa_tuple(char *buf, size_t size, const double *x, int n)
{
    size_t used = 0;
    char r[32];
    used += (size_t)snprintf(buf, size, "(");
    for (int i = 0; i < n && used < size; i++)
        used += (size_t)snprintf(buf + used, size - used, "%s%s", i ? ", " : "", sa_repr(r, x[i]));
    if (used < size) snprintf(buf + used, size - used, ")");
    return buf;
}

/* ------------------------------------------------------------------ JSON (the serialized FMU state) */
enum { J_NULL, J_BOOL, J_NUMBER, J_STRING, J_ARRAY, J_OBJECT };
typedef struct JValue {
    int type;
    double number;
    int integral; /* a number written without fraction or exponent (a Python int) */
    int boolean;
    char *string;
    struct JValue *items; /* array items or object values */
    char **keys;
    int n;
} JValue;

static void json_free(JValue *v)
{
    if (v == NULL) return;
    free(v->string);
    for (int i = 0; i < v->n; i++) {
        json_free(&v->items[i]);
        if (v->keys) free(v->keys[i]);
    }
    free(v->items);
    free(v->keys);
    memset(v, 0, sizeof *v);
}

typedef struct {
    const char *p, *end, *start;
    char error[160];
} JParser;

static int json_value(JParser *jp, JValue *out, int depth);

static void skip_ws(JParser *jp)
{
    while (jp->p < jp->end && (*jp->p == ' ' || *jp->p == '\t' || *jp->p == '\n' || *jp->p == '\r')) jp->p++;
}

static int json_error(JParser *jp, const char *what)
{
    if (!jp->error[0]) snprintf(jp->error, sizeof jp->error, "%s at byte %ld", what, (long)(jp->p - jp->start));
    return -1;
}

static int literal(JParser *jp, const char *word)
{
    size_t n = strlen(word);
    if ((size_t)(jp->end - jp->p) >= n && memcmp(jp->p, word, n) == 0) {
        jp->p += n;
        return 1;
    }
    return 0;
}

static int json_string(JParser *jp, char **out)
{
    jp->p++; /* the opening quote */
    size_t cap = 16, len = 0;
    char *buf = malloc(cap);
    if (buf == NULL) return json_error(jp, "out of memory");
    while (jp->p < jp->end && *jp->p != '"') {
        unsigned char ch = (unsigned char)*jp->p++;
        if (ch < 0x20) {
            free(buf);
            return json_error(jp, "invalid control character in a string");
        }
        if (ch == '\\') {
            if (jp->p >= jp->end) break;
            char esc = *jp->p++;
            switch (esc) {
            case 'n': ch = '\n'; break;
            case 't': ch = '\t'; break;
            case 'r': ch = '\r'; break;
            case 'b': ch = '\b'; break;
            case 'f': ch = '\f'; break;
            case 'u': {
                if (jp->end - jp->p < 4) {
                    free(buf);
                    return json_error(jp, "invalid \\u escape");
                }
                char hex[5] = {jp->p[0], jp->p[1], jp->p[2], jp->p[3], 0};
                jp->p += 4;
                long code = strtol(hex, NULL, 16);
                ch = code < 0x80 ? (unsigned char)code : '?';
                break;
            }
            default: ch = (unsigned char)esc; break;
            }
        }
        if (len + 2 > cap) {
            char *grown = realloc(buf, cap *= 2);
            if (grown == NULL) {
                free(buf);
                return json_error(jp, "out of memory");
            }
            buf = grown;
        }
        buf[len++] = (char)ch;
    }
    if (jp->p >= jp->end) {
        free(buf);
        return json_error(jp, "unterminated string");
    }
    jp->p++;
    buf[len] = '\0';
    *out = buf;
    return 0;
}

static int json_items(JParser *jp, JValue *out, int object, int depth)
{
    jp->p++;
    out->type = object ? J_OBJECT : J_ARRAY;
    int cap = 0;
    skip_ws(jp);
    if (jp->p < jp->end && *jp->p == (object ? '}' : ']')) {
        jp->p++;
        return 0;
    }
    for (;;) {
        if (out->n == cap) {
            cap = cap ? 2 * cap : 8;
            JValue *items = realloc(out->items, (size_t)cap * sizeof *items);
            if (items == NULL) return json_error(jp, "out of memory");
            out->items = items;
            if (object) {
                char **keys = realloc(out->keys, (size_t)cap * sizeof *keys);
                if (keys == NULL) return json_error(jp, "out of memory");
                out->keys = keys;
            }
        }
        memset(&out->items[out->n], 0, sizeof out->items[0]);
        if (object) {
            out->keys[out->n] = NULL;
            skip_ws(jp);
            if (jp->p >= jp->end || *jp->p != '"') return json_error(jp, "expected a property name");
            if (json_string(jp, &out->keys[out->n]) != 0) return -1;
            skip_ws(jp);
            if (jp->p >= jp->end || *jp->p != ':') {
                out->n++;
                return json_error(jp, "expected ':'");
            }
            jp->p++;
        }
        int rc = json_value(jp, &out->items[out->n], depth + 1);
        out->n++;
        if (rc != 0) return -1;
        skip_ws(jp);
        if (jp->p < jp->end && *jp->p == ',') {
            jp->p++;
            continue;
        }
        if (jp->p < jp->end && *jp->p == (object ? '}' : ']')) {
            jp->p++;
            return 0;
        }
        return json_error(jp, object ? "expected ',' or '}'" : "expected ',' or ']'");
    }
}

static int json_value(JParser *jp, JValue *out, int depth)
{
    if (depth > 32) return json_error(jp, "nested too deeply");
    skip_ws(jp);
    if (jp->p >= jp->end) return json_error(jp, "expecting a value");
    char ch = *jp->p;
    if (ch == '{' || ch == '[') return json_items(jp, out, ch == '{', depth);
    if (ch == '"') {
        out->type = J_STRING;
        return json_string(jp, &out->string);
    }
    if (literal(jp, "null")) return out->type = J_NULL, 0;
    if (literal(jp, "true")) return out->type = J_BOOL, out->boolean = 1, 0;
    if (literal(jp, "false")) return out->type = J_BOOL, out->boolean = 0, 0;
    out->type = J_NUMBER;
    if (literal(jp, "NaN")) return out->number = NAN, 0;
    if (literal(jp, "Infinity")) return out->number = INFINITY, 0;
    if (literal(jp, "-Infinity")) return out->number = -INFINITY, 0;
    const char *begin = jp->p;
    if (jp->p < jp->end && *jp->p == '-') jp->p++;
    int integral = 1;
    while (jp->p < jp->end && (isdigit((unsigned char)*jp->p) || strchr(".eE+-", *jp->p))) {
        if (!isdigit((unsigned char)*jp->p)) integral = 0;
        jp->p++;
    }
    if (jp->p == begin || (jp->p - begin == 1 && *begin == '-')) return json_error(jp, "expecting a value");
    char text[64];
    size_t n = (size_t)(jp->p - begin);
    if (n >= sizeof text) return json_error(jp, "number too long");
    memcpy(text, begin, n);
    text[n] = '\0';
    char *stop;
    out->number = strtod(text, &stop);
    if (*stop != '\0') return json_error(jp, "invalid number");
    out->integral = integral;
    return 0;
}

/* the value of key in an object: the last one when the key repeats, as Python's json.loads keeps it */
static const JValue *json_get(const JValue *object, const char *key)
{
    for (int i = object->type == J_OBJECT ? object->n : 0; i-- > 0;)
        if (strcmp(object->keys[i], key) == 0) return &object->items[i];
    return NULL;
}

/* a growing text buffer */
typedef struct {
    char *data;
    size_t len, cap;
    int failed;
} Text;

static void put(Text *t, const char *fmt, ...)
{
    if (t->failed) return;
    for (;;) {
        va_list ap;
        va_start(ap, fmt);
        int n = vsnprintf(t->data ? t->data + t->len : NULL, t->data ? t->cap - t->len : 0, fmt, ap);
        va_end(ap);
        if (n < 0) {
            t->failed = 1;
            return;
        }
        if (t->data && t->len + (size_t)n < t->cap) {
            t->len += (size_t)n;
            return;
        }
        size_t cap = t->cap ? t->cap : 4096;
        while (cap <= t->len + (size_t)n) cap *= 2;
        char *grown = realloc(t->data, cap);
        if (grown == NULL) {
            t->failed = 1;
            return;
        }
        t->data = grown, t->cap = cap;
    }
}

static void put_number(Text *t, double x)
{
    char r[32];
    if (isnan(x))
        put(t, "NaN");
    else if (isinf(x))
        put(t, x > 0 ? "Infinity" : "-Infinity");
    else
        put(t, "%s", sa_repr(r, x));
}

static void put_string(Text *t, const char *str)
{
    put(t, "\"");
    for (const unsigned char *c = (const unsigned char *)str; *c; c++) {
        if (*c == '"' || *c == '\\')
            put(t, "\\%c", *c);
        else if (*c < 0x20)
            put(t, "\\u%04x", *c);
        else
            put(t, "%c", *c);
    }
    put(t, "\"");
}

/* ------------------------------------------------------------------ FMU states */
#define STATE_MAGIC 0x53414e53u /* "SANS" */

typedef struct {
    uint32_t magic;
    char model[64];
    int nvars;
    uint32_t crc;
    int parsed;         /* 1: from a deserialized state (tree), 0: a snapshot of an instance */
    Instance snapshot;  /* values, base record, extra; strings owned */
    JValue tree;
    char *serialized;   /* the JSON text, made on request */
    size_t serialized_len;
} SaState;

static void state_free_contents(SaState *st)
{
    if (!st->parsed)
        for (int vr = 0; vr < SA_NVARS; vr++) free(st->snapshot.string[vr]);
    json_free(&st->tree);
    free(st->serialized);
    st->serialized = NULL;
}

/* the variables, base record and extra of s copied into dest (strings duplicated); -1 out of memory */
static int copy_values(Instance *dest, const Instance *src)
{
    char *strings[SA_NVARS] = {0};
    for (int vr = 0; vr < SA_NVARS; vr++) {
        if (src->string[vr] != NULL && (strings[vr] = strdup(src->string[vr])) == NULL) {
            for (int k = 0; k < vr; k++) free(strings[k]);
            return -1;
        }
    }
    for (int vr = 0; vr < SA_NVARS; vr++) free(dest->string[vr]);
    memcpy(dest->real, src->real, sizeof dest->real);
    memcpy(dest->integer, src->integer, sizeof dest->integer);
    memcpy(dest->string, strings, sizeof dest->string);
    dest->start_time = src->start_time, dest->time = src->time, dest->step_count = src->step_count;
    dest->state = src->state;
    memcpy(dest->failure, src->failure, sizeof dest->failure);
    dest->has_failure = src->has_failure;
    memcpy(dest->extra, src->extra, sizeof dest->extra);
    dest->cache = src->cache;
    dest->cache_valid = src->cache_valid;
    return 0;
}

/* a snapshot checked and built from a deserialized tree (SoftArmSlave._checked_state); 0, or -1 with
   a message */
static int snapshot_from_tree(const JValue *tree, Instance *dest, char *err, size_t size)
{
    const JValue *tag = json_get(tree, "__model__");
    if (tree->type != J_OBJECT || tag == NULL)
        return fail(err, size, "the argument is not an FMU state of a softarm FMU");
    int same = tag->type == J_ARRAY && tag->n == 3 && tag->items[0].type == J_STRING &&
               strcmp(tag->items[0].string, SA_MODEL_NAME) == 0 && tag->items[1].type == J_NUMBER &&
               tag->items[1].number == SA_NVARS && tag->items[2].type == J_NUMBER &&
               tag->items[2].number == (double)SA_MODEL_CRC;
    if (!same) {
        const char *owner = tag->type == J_ARRAY && tag->n > 0 && tag->items[0].type == J_STRING
                                ? tag->items[0].string
                                : "another FMU";
        return fail(err, size, "the FMU state belongs to %s (a different variable list), not to this %s", owner,
                      SA_MODEL_NAME);
    }
    char missing[SA_MESSAGE_SIZE / 2] = "";
    int n_missing = 0;
    for (int vr = 0; vr < SA_NVARS + 2 && n_missing < 5; vr++) {
        const char *name = vr < SA_NVARS ? SA_VARIABLES[vr].name : (vr == SA_NVARS ? "__base__" : "__extra__");
        if (json_get(tree, name) == NULL) {
            size_t used = strlen(missing);
            snprintf(missing + used, sizeof missing - used, "%s%s", n_missing ? ", " : "", name);
            n_missing++;
        }
    }
    if (n_missing) return fail(err, size, "the FMU state is partial: %s missing", missing);
    const JValue *base = json_get(tree, "__base__");
    int state_index = -1;
    if (base->type == J_ARRAY && base->n == 5 && base->items[3].type == J_STRING)
        for (int k = 0; k < SA_N_FMI_STATES; k++)
            if (strcmp(base->items[3].string, SA_FMI_STATE_NAMES[k]) == 0) state_index = k;
    if (state_index < 0) return fail(err, size, "the FMU state's time and state record is malformed");
    for (int vr = 0; vr < SA_NVARS; vr++) {
        const SaVariable *v = &SA_VARIABLES[vr];
        const JValue *x = json_get(tree, v->name);
        int ok = (v->kind == SA_REAL && x->type == J_NUMBER) || (v->kind == SA_INTEGER && x->type == J_NUMBER && x->integral) ||
                 (v->kind == SA_BOOLEAN && x->type == J_BOOL) || (v->kind == SA_STRING && x->type == J_STRING);
        if (!ok) return fail(err, size, "the FMU state's %s is not a %s", v->name, TYPE_NAMES[v->kind]);
        /* a state this FMU made holds finite Reals only (SoftArmSlave._checked_state) */
        if (v->kind == SA_REAL && !isfinite(x->number)) {
            char r[32];
            return fail(err, size, "the FMU state's %s = %s is not finite: nothing was changed", v->name,
                        sa_repr(r, x->number));
        }
    }
    const JValue *extra = json_get(tree, "__extra__");
    int extra_ok = extra->type == J_ARRAY && extra->n == SA_N_EXTRA;
    for (int i = 0; extra_ok && i < extra->n; i++) extra_ok = extra->items[i].type == J_NUMBER;
    /* start time and time finite, the step count a whole number >= 0 */
    int base_ok = base->items[0].type == J_NUMBER && isfinite(base->items[0].number) &&
                  base->items[1].type == J_NUMBER && isfinite(base->items[1].number) &&
                  base->items[2].type == J_NUMBER && base->items[2].integral && base->items[2].number >= 0 &&
                  (base->items[4].type == J_NULL || base->items[4].type == J_STRING);
    if (!extra_ok || !base_ok)
        return fail(err, size, "the FMU state is malformed (%s)",
                      !extra_ok ? "its __extra__ is not the model's list of numbers" : "its __base__ entries have wrong types");
    for (int vr = 0; vr < SA_NVARS; vr++) {
        const JValue *x = json_get(tree, SA_VARIABLES[vr].name);
        switch (SA_VARIABLES[vr].kind) {
        case SA_REAL: dest->real[vr] = x->number; break;
        case SA_INTEGER: dest->integer[vr] = (int)x->number; break;
        case SA_BOOLEAN: dest->integer[vr] = x->boolean; break;
        default:
            dest->string[vr] = strdup(x->string);
            if (dest->string[vr] == NULL) return fail(err, size, "out of memory");
        }
    }
    dest->start_time = base->items[0].number;
    dest->time = base->items[1].number;
    dest->step_count = (long long)base->items[2].number;
    dest->state = state_index;
    dest->has_failure = base->items[4].type == J_STRING;
    snprintf(dest->failure, sizeof dest->failure, "%s", dest->has_failure ? base->items[4].string : "");
    for (int i = 0; i < SA_N_EXTRA; i++) dest->extra[i] = extra->items[i].number;
    return 0;
}

static int serialize(SaState *st)
{
    if (st->serialized != NULL) return 0;
    if (st->parsed) return -1; /* a parsed state keeps its text (set at deserialization) */
    const Instance *x = &st->snapshot;
    Text t = {0};
    put(&t, "{");
    for (int vr = 0; vr < SA_NVARS; vr++) {
        put_string(&t, SA_VARIABLES[vr].name);
        put(&t, ": ");
        switch (SA_VARIABLES[vr].kind) {
        case SA_REAL: put_number(&t, x->real[vr]); break;
        case SA_INTEGER: put(&t, "%d", x->integer[vr]); break;
        case SA_BOOLEAN: put(&t, x->integer[vr] ? "true" : "false"); break;
        default: put_string(&t, x->string[vr] ? x->string[vr] : ""); break;
        }
        put(&t, ", ");
    }
    put(&t, "\"__base__\": [");
    put_number(&t, x->start_time);
    put(&t, ", ");
    put_number(&t, x->time);
    put(&t, ", %lld, \"%s\", ", x->step_count, SA_FMI_STATE_NAMES[x->state]);
    if (x->has_failure)
        put_string(&t, x->failure);
    else
        put(&t, "null");
    put(&t, "], \"__extra__\": [");
    for (int i = 0; i < SA_N_EXTRA; i++) {
        if (i) put(&t, ", ");
        put_number(&t, x->extra[i]);
    }
    put(&t, "], \"__model__\": [");
    put_string(&t, st->model);
    put(&t, ", %d, %u]}", st->nvars, (unsigned)st->crc);
    if (t.failed) {
        free(t.data);
        return -1;
    }
    st->serialized = t.data;
    st->serialized_len = t.len;
    return 0;
}

int sa_is_state(const void *state)
{
    if (sa_live(state, SA_LIVE_STATE)) return 1;
    /* not this binary's: another softarm binary's state (its model name tells whose) is read as the FMU
       states of the Python FMUs are; one this binary freed, or NULL, is not read */
    return state != NULL && !sa_freed(state, SA_LIVE_STATE) && ((const SaState *)state)->magic == STATE_MAGIC;
}

int sa_state_capture(const Instance *s, void **state, char *err, size_t size)
{
    SaState *st = *state;
    if (sa_live(st, SA_LIVE_STATE)) { /* FMI: an earlier state of this binary may be overwritten */
        state_free_contents(st);
        st->parsed = 0;
        memset(&st->snapshot, 0, sizeof st->snapshot);
    } else {
        st = calloc(1, sizeof *st);
        if (st == NULL || sa_live_add(st, SA_LIVE_STATE) != 0) {
            free(st);
            return fail(err, size, "out of memory");
        }
    }
    st->magic = STATE_MAGIC;
    snprintf(st->model, sizeof st->model, "%s", SA_MODEL_NAME);
    st->nvars = SA_NVARS;
    st->crc = SA_MODEL_CRC;
    if (copy_values(&st->snapshot, s) != 0) {
        sa_live_remove(st, SA_LIVE_STATE);
        free(st);
        *state = NULL;
        return fail(err, size, "out of memory");
    }
    *state = st;
    return 0;
}

int sa_state_restore(Instance *s, const void *state, char *err, size_t size)
{
    const SaState *st = state;
    if (!sa_is_state(st)) return fail(err, size, "the argument is not an FMU state of a softarm FMU");
    Instance *incoming = calloc(1, sizeof *incoming);
    Instance *before = calloc(1, sizeof *before);
    int rc = 0;
    if (incoming == NULL || before == NULL) {
        rc = fail(err, size, "out of memory");
        goto done;
    }
    if (st->parsed) {
        if ((rc = snapshot_from_tree(&st->tree, incoming, err, size)) != 0) goto done;
    } else {
        if (strcmp(st->model, SA_MODEL_NAME) != 0 || st->nvars != SA_NVARS || st->crc != SA_MODEL_CRC) {
            rc = fail(err, size, "the FMU state belongs to %s (a different variable list), not to this %s", st->model,
                      SA_MODEL_NAME);
            goto done;
        }
        if (copy_values(incoming, &st->snapshot) != 0) {
            rc = fail(err, size, "out of memory");
            goto done;
        }
    }
    int me_state = SA_ME_ONLY_STATE(incoming->state);
    int cs_state = SA_CS_ONLY_STATE(incoming->state);
    if ((s->model_exchange && cs_state) || (!s->model_exchange && me_state)) {
        rc = fail(err, size, "the FMU state was taken in state '%s' of a %s instance; this one is %s",
                  SA_FMI_STATE_NAMES[incoming->state], me_state ? "Model Exchange" : "co-simulation",
                  s->model_exchange ? "Model Exchange" : "co-simulation");
        goto done;
    }
    if (copy_values(before, s) != 0 || copy_values(s, incoming) != 0) {
        rc = fail(err, size, "out of memory");
        goto done;
    }
    char why[SA_MESSAGE_SIZE];
    if (sa_model_restore(s, why, sizeof why) != 0) {
        copy_values(s, before); /* all or nothing */
        rc = fail(err, size, "the FMU state is malformed (%.4000s)", why);
    }
done:
    if (incoming) {
        for (int vr = 0; vr < SA_NVARS; vr++) free(incoming->string[vr]);
        free(incoming);
    }
    if (before) {
        for (int vr = 0; vr < SA_NVARS; vr++) free(before->string[vr]);
        free(before);
    }
    return rc;
}

int sa_state_free(void **state)
{
    if (state == NULL || *state == NULL) return 0;
    SaState *st = *state;
    *state = NULL;
    if (!sa_live_remove(st, SA_LIVE_STATE)) return -1; /* freed already, or never one: not touched */
    state_free_contents(st);
    /* a volatile store: the optimiser cannot drop it as dead before free (a stale pointer beyond the
       freed list then shows no magic) */
    *(volatile uint32_t *)&st->magic = 0;
    free(st);
    return 0;
}

int sa_state_serialize(void *state, const char **text, size_t *length, char *err, size_t size)
{
    SaState *st = state;
    if (!sa_is_state(st)) return fail(err, size, "the argument is not an FMU state of a softarm FMU");
    if (serialize(st) != 0) return fail(err, size, "out of memory");
    *text = st->serialized;
    *length = st->serialized_len;
    return 0;
}

int sa_state_deserialize(const char *in, size_t size, void **state, char *err, size_t err_size)
{
    JParser jp = {in, in + size, in, ""};
    JValue tree = {0};
    /* the text must be UTF-8 JSON (as json.loads of bytes.decode('utf-8') requires) */
    for (size_t i = 0; i < size; i++) {
        unsigned char b = (unsigned char)in[i];
        if ((b >= 0x80 && b < 0xC2) || b >= 0xF5)
            return fail(err, err_size, "the %zu bytes are not a serialized softarm FMU state (not UTF-8: byte 0x%02x at %zu)",
                        size, b, i);
    }
    int rc = json_value(&jp, &tree, 0);
    if (rc == 0) {
        skip_ws(&jp);
        if (jp.p != jp.end) rc = json_error(&jp, "extra data");
    }
    if (rc != 0) {
        json_free(&tree);
        return fail(err, err_size, "the %zu bytes are not a serialized softarm FMU state (JSON: %s)", size, jp.error);
    }
    if (tree.type != J_OBJECT || json_get(&tree, "__model__") == NULL) {
        json_free(&tree);
        return fail(err, err_size, "the %zu bytes are not a serialized softarm FMU state", size);
    }
    SaState *st = calloc(1, sizeof *st);
    char *text = malloc(size + 1);
    if (st == NULL || text == NULL || sa_live_add(st, SA_LIVE_STATE) != 0) {
        free(st);
        free(text);
        json_free(&tree);
        return fail(err, err_size, "out of memory");
    }
    memcpy(text, in, size);
    text[size] = '\0';
    st->magic = STATE_MAGIC;
    st->parsed = 1;
    st->tree = tree;
    st->serialized = text;
    st->serialized_len = size;
    *state = st;
    return 0;
}

/* ------------------------------------------------------------------ the calls' version-neutral part
   What an FMI call does once its layer checked the instance and the call's state and translated the FMI
   types; a refusal is the whole message in err (the call's name first), which the layer logs its way. */
static const char *const CAUSALITY_NAMES[4] = {"parameter", "input", "output", "local"};
static const char *const VARIABILITY_NAMES[5] = {"fixed", "tunable", "continuous", "discrete", "constant"};

void sa_set_start_values(Instance *s)
{
    for (int vr = 0; vr < SA_NVARS; vr++) {
        const SaVariable *v = &SA_VARIABLES[vr];
        s->real[vr] = v->real_start;
        s->integer[vr] = v->int_start;
        if (v->kind == SA_STRING) {
            char *copy = strdup(v->string_start);
            if (copy != NULL) {
                free(s->string[vr]);
                s->string[vr] = copy;
            }
        }
    }
}

void sa_instance_free(Instance *s)
{
    if (s == NULL) return;
    for (int vr = 0; vr < SA_NVARS; vr++) free(s->string[vr]);
    free(s->fmi.instance_name);
    free(s);
}

Instance *sa_instance_new(const char *name, int model_exchange)
{
    Instance *s = calloc(1, sizeof *s);
    if (s == NULL) return NULL;
    s->fmi.instance_name = strdup(name);
    s->fmi.model_identifier = SA_MODEL_IDENTIFIER;
    s->state = ST_INSTANTIATED;
    s->model_exchange = model_exchange;
    sa_set_start_values(s);
    int ok = s->fmi.instance_name != NULL;
    for (int vr = 0; vr < SA_NVARS; vr++)
        if (SA_VARIABLES[vr].kind == SA_STRING && s->string[vr] == NULL) ok = 0;
    if (!ok) {
        sa_instance_free(s);
        return NULL;
    }
    sa_model_reset(s);
    return s;
}

void sa_instance_reset(Instance *s)
{
    sa_set_start_values(s);
    s->start_time = s->time = 0.0;
    s->step_count = 0;
    s->has_failure = 0;
    s->state = ST_INSTANTIATED;
    /* the model's own state as just instantiated too (fmi2Reset and fmi3Reset both promise that) */
    sa_model_reset(s);
}

int sa_check_experiment(const char *call, double start, int stop_defined, double stop, char *err, size_t size)
{
    char a[32], b[32];
    if (!isfinite(start)) return fail(err, size, "%s: startTime = %s s must be finite", call, sa_repr(a, start));
    if (stop_defined && !(stop >= start))
        return fail(err, size, "%s: stopTime = %s s must be >= startTime = %s s", call, sa_repr(a, stop),
                    sa_repr(b, start));
    return 0;
}

int sa_initialization_failed(Instance *s, const char *why)
{
    snprintf(s->failure, sizeof s->failure, "exitInitializationMode failed: %.4000s", why);
    s->has_failure = 1;
    return -1;
}

int sa_initialize(Instance *s)
{
    char why[SA_MESSAGE_SIZE];
    s->step_count = 0;
    s->time = s->start_time;
    s->has_failure = 0;
    if (sa_model_initialize(s, why, sizeof why) != 0) return sa_initialization_failed(s, why);
    return 0;
}

/* ------------------------------------------------------------------ variable access */
int sa_check_variable(const Instance *s, const char *call, unsigned vr, int kind, int setting,
                      const char *const type_names[4], char *err, size_t size)
{
    const SaVariable *v = &SA_VARIABLES[vr];
    if (v->kind != kind)
        return fail(err, size, "%s: value reference %u is %s, a %s variable, not %s", call, vr, v->name,
                    type_names[v->kind], type_names[kind]);
    if (!setting) return 0;
    int settable = (v->causality == SA_PARAMETER && (v->variability == SA_FIXED || v->variability == SA_TUNABLE)) ||
                   (v->causality == SA_INPUT && (v->variability == SA_CONTINUOUS || v->variability == SA_DISCRETE));
    if (!settable)
        return fail(err, size, "%s: %s (value reference %u) has causality %s: it cannot be set", call, v->name, vr,
                    CAUSALITY_NAMES[v->causality]);
    char when[200];
    if (!sa_settable(s, v, when, sizeof when))
        return fail(err, size, "%s: %s (value reference %u) is a %s %s and can be set %s, not in state '%s'", call,
                    v->name, vr, VARIABILITY_NAMES[v->variability], CAUSALITY_NAMES[v->causality], when,
                    SA_FMI_STATE_NAMES[s->state]);
    return 0;
}

void sa_preview(Instance *s)
{
    if (SA_BEFORE_INITIALIZATION(s->state)) sa_model_initial_outputs(s);
}

int sa_computed_values(Instance *s, const char *call, const unsigned vr[], size_t n, double dx[], char *err,
                       size_t size)
{
#if SA_N_STATES > 0
    int running = s->model_exchange && (s->state == ST_EVENT_MODE || s->state == ST_CONTINUOUS_TIME_MODE);
    int needed = 0;
    for (size_t i = 0; i < n && !needed; i++)
        needed = (vr[i] >= SA_NVARS && vr[i] < SA_VR_DERIVATIVE(SA_N_STATES)) ||
                 (running && vr[i] < SA_NVARS && SA_VARIABLES[vr[i]].causality == SA_OUTPUT);
    char why[SA_MESSAGE_SIZE];
    if (needed && sa_model_derivatives(s, dx, why, sizeof why) != 0) return fail(err, size, "%s: %s", call, why);
#else
    (void)s, (void)call, (void)vr, (void)n, (void)dx, (void)err, (void)size;
#endif
    return 0;
}

/* ------------------------------------------------------------------ co-simulation steps */
int sa_check_step(const Instance *s, const char *call, const char *set_state_call, double t, double h, char *err,
                  size_t size)
{
    char a[32], b[32];
    double expected = s->time;
    if (!(h > 0.0 && isfinite(h)))
        return fail(err, size, "%s at t = %s s: communicationStepSize = %s s must be finite and > 0", call,
                    sa_repr(a, t), sa_repr(b, h));
    if (fabs(t - expected) > SA_TIME_TOLERANCE * fmax(1.0, fabs(expected)))
        return fail(err, size,
                    "%s at t = %s s, but this FMU is at t = %s s: communication points must follow each other (no "
                    "rollback without %s)",
                    call, sa_repr(a, t), sa_repr(b, expected), set_state_call);
    return 0;
}

int sa_check_model_step(Instance *s, const char *call, double t, double h, char *err, size_t size)
{
    char why[SA_MESSAGE_SIZE], a[32];
    if (sa_model_check_step(s, t, h, why, sizeof why)) return fail(err, size, "%s at t = %s s: %s", call, sa_repr(a, t), why);
    return 0;
}

/* ------------------------------------------------------------------ Model Exchange */
int sa_set_time(Instance *s, const char *call, double time, char *err, size_t size)
{
    char a[32];
    if (!isfinite(time)) return fail(err, size, "%s: time = %s s must be finite", call, sa_repr(a, time));
    s->time = time;
    return 0;
}

#if SA_N_STATES > 0
/* a vector of the host: n must be expected, the array not NULL */
static int check_vector(const char *call, const void *x, size_t n, size_t expected, const char *what, char *err,
                        size_t size)
{
    if (n != expected) return fail(err, size, "%s: %zu %s given, this FMU has %zu", call, n, what, expected);
    if (n > 0 && x == NULL) return fail(err, size, "%s: NULL array for %zu values", call, n);
    return 0;
}

int sa_set_continuous_states(Instance *s, const char *call, const double x[], size_t nx, char *err, size_t size)
{
    if (check_vector(call, x, nx, SA_N_STATES, "states", err, size) != 0) return -1;
    char a[32], b[32];
    for (size_t i = 0; i < nx; i++)
        if (!isfinite(x[i]))
            return fail(err, size, "%s at t = %s s: state %s = %s must be finite", call, sa_repr(a, s->time),
                        SA_VARIABLES[SA_STATE_VRS[i]].name, sa_repr(b, x[i]));
    for (size_t i = 0; i < nx; i++) s->real[SA_STATE_VRS[i]] = x[i];
    return 0;
}

int sa_get_continuous_states(Instance *s, const char *call, double x[], size_t nx, char *err, size_t size)
{
    if (check_vector(call, x, nx, SA_N_STATES, "states", err, size) != 0) return -1;
    sa_preview(s);
    for (size_t i = 0; i < nx; i++) x[i] = s->real[SA_STATE_VRS[i]];
    return 0;
}

int sa_get_derivatives(Instance *s, const char *call, double dx[], size_t nx, char *err, size_t size)
{
    if (check_vector(call, dx, nx, SA_N_STATES, "derivatives", err, size) != 0) return -1;
    sa_preview(s);
    char why[SA_MESSAGE_SIZE];
    if (sa_model_derivatives(s, dx, why, sizeof why) != 0) return fail(err, size, "%s: %s", call, why);
    return 0;
}

int sa_get_event_indicators(Instance *s, const char *call, double z[], size_t nz, char *err, size_t size)
{
    if (check_vector(call, z, nz, SA_N_EVENT_INDICATORS, "event indicators", err, size) != 0) return -1;
    sa_preview(s);
    sa_model_event_indicators(s, z);
    return 0;
}

int sa_get_nominals(const Instance *s, const char *call, double nominals[], size_t nx, char *err, size_t size)
{
    (void)s;
    if (check_vector(call, nominals, nx, SA_N_STATES, "nominals", err, size) != 0) return -1;
    for (size_t i = 0; i < nx; i++) nominals[i] = SA_STATE_NOMINALS[i];
    return 0;
}

int sa_event(Instance *s, const char *call, char *err, size_t size)
{
    char why[SA_MESSAGE_SIZE];
    if (!sa_model_event(s, why, sizeof why)) return 0;
    snprintf(s->failure, sizeof s->failure, "%s", why);
    s->has_failure = 1;
    return fail(err, size, "%s: %s", call, why);
}

int sa_directional_derivative(Instance *s, const char *call, const unsigned known[], size_t nk, const double dv_known[],
                              const unsigned unknown[], size_t nu, double dv_unknown[], char *err, size_t size)
{
    char why[SA_MESSAGE_SIZE];
    if (sa_model_directional_derivative(s, known, nk, dv_known, unknown, nu, dv_unknown, why, sizeof why) != 0)
        return fail(err, size, "%s: %s", call, why);
    return 0;
}
#endif

/* ------------------------------------------------------------------ the FMU state calls */
int sa_get_fmu_state(const Instance *s, const char *call, void **state, char *err, size_t size)
{
    if (state == NULL) return fail(err, size, "%s: the state pointer is NULL", call);
    char why[SA_MESSAGE_SIZE];
    if (sa_state_capture(s, state, why, sizeof why) != 0) return fail(err, size, "%s: %s", call, why);
    return 0;
}

int sa_set_fmu_state(Instance *s, const char *call, const void *state, char *err, size_t size)
{
    char why[SA_MESSAGE_SIZE];
    if (sa_state_restore(s, state, why, sizeof why) != 0) return fail(err, size, "%s: %s", call, why);
    return 0;
}

int sa_serialized_fmu_state_size(const char *call, void *state, size_t *length, char *err, size_t size)
{
    const char *text;
    char why[SA_MESSAGE_SIZE];
    if (length == NULL || !sa_is_state(state))
        return fail(err, size, "%s: the argument is not an FMU state of a softarm FMU", call);
    if (sa_state_serialize(state, &text, length, why, sizeof why) != 0) return fail(err, size, "%s: %s", call, why);
    return 0;
}

int sa_serialize_fmu_state(const char *call, void *state, void *out, size_t out_size, char *err, size_t size)
{
    const char *text;
    size_t length;
    char why[SA_MESSAGE_SIZE];
    if (sa_state_serialize(state, &text, &length, why, sizeof why) != 0) return fail(err, size, "%s: %s", call, why);
    if (length > out_size || (length > 0 && out == NULL))
        return fail(err, size, "%s: %zu bytes given, %zu needed", call, out_size, length);
    memcpy(out, text, length);
    return 0;
}

int sa_deserialize_fmu_state(const char *call, const void *in, size_t in_size, void **state, char *err, size_t size)
{
    if (state == NULL || (in_size > 0 && in == NULL)) return fail(err, size, "%s: NULL argument", call);
    char why[SA_MESSAGE_SIZE];
    if (sa_state_deserialize(in, in_size, state, why, sizeof why) != 0) return fail(err, size, "%s: %s", call, why);
    return 0;
}
