/* The public relay's sending thread (biped_sim/ros/relay.py): CDR bytes queued by the walk's
 * thread are published by a thread of its own, which never takes the GIL.
 *
 * Why compiled (measured, README "The public relay keeps every foreign reader off the walk's
 * thread"): rclpy's publish holds the GIL while Fast DDS sends, so a send stuck on a SIGKILLed reader's
 * shared-memory port froze the walk; a Python relay thread (ctypes, GIL released for the
 * call) removed that stall but took the GIL for every message and left the slow-reader rate
 * where it was (73.8 % of the rate without a reader). This thread takes no GIL at all.
 *
 * Relay(publish_fn, capacity, gather_s=0.0, batch=False)
 *   publish_fn  the address of rcl_publish_serialized_message (or any function of that
 *               signature: int f(const void *publisher, const rcutils_uint8_array_t *, void *))
 *   capacity    the queue's bound in messages; when full the oldest is dropped (keep_last)
 *   gather_s    after a wake-up from an empty queue, wait this long so that a burst is sent
 *               together: the reader's listener then wakes once per burst, not per message
 *               (cut short by a prompt question: put_bundle)
 *   batch       run the thread under SCHED_BATCH: its wake-ups never preempt the walk
 * put(publisher_address, data) -> bool   queue a copy of the bytes (False: stopped, over the
 *                                        publisher's rate, or out of memory: counted dropped)
 * limit(publisher_address)               give the publisher a token bucket (the others have
 *                                        no limit)
 * set_rate(rate, burst)                  each limited publisher: at most `rate` messages a
 *                                        second (wall clock) after a burst of `burst`; a message
 *                                        over it is not queued (counted as limited). rate 0:
 *                                        no limit. A steady stream faster than `rate` is thinned
 *                                        evenly (one message each time a token is due), not cut
 *                                        after `burst`. Every bucket starts full again
 * freeze_clock(ns)                       the buckets' clock stands at ns (tests; 0: the real
 *                                        CLOCK_MONOTONIC again)
 * route(index, publisher_address)        the publisher of a bundle's topic index (0: none)
 * put_bundle(data, question=-1, prompt=False) -> int
 *                                        queue the records of a bundle (biped_sim/ros/bundle.py:
 *                                        the CDR bytes of a std_msgs/UInt8MultiArray of records)
 *                                        whose topic has a route; the last record, when its topic
 *                                        index is `question`, whatever its writer's rate (a step
 *                                        start or a heel strike: a foreign controller answers it),
 *                                        and with `prompt` it is sent at once, not after the
 *                                        gather (a foreign controller waits for it); returns how
 *                                        many were queued
 * stats() -> dict                        sent, dropped, limited, failed, queued, busy_s,
 *                                        prompted (gathers a prompt question cut short or let
 *                                        begin not at all), gathering (1: waiting one out)
 * live_threads() -> int                  relay threads still running in the process
 * stop(timeout_s=1.0) -> bool            send what is queued, end the thread; False when it
 *                                        is still inside a send after timeout_s: it then sends
 *                                        nothing more once that send returns
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <errno.h>
#include <pthread.h>
#include <sched.h>
#include <signal.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

/* rcutils_uint8_array_t (rcutils/types/uint8_array.h) and its rcutils_allocator_t */
typedef struct { void *allocate, *deallocate, *reallocate, *zero_allocate, *state; } rc_allocator;
typedef struct {
    uint8_t *buffer;
    size_t buffer_length;
    size_t buffer_capacity;
    rc_allocator allocator;
} rc_uint8_array;
typedef int (*publish_fn)(const void *publisher, const rc_uint8_array *msg, void *allocation);

typedef struct { void *publisher; size_t len; uint8_t *data; } item;

/* a publisher's token bucket (tokens in units of 1e-9 message: integer arithmetic) */
typedef struct { void *publisher; int64_t tokens, last_ns; } bucket;
#define MAX_BUCKETS 32          /* limited writers of one relay (a node has at most about 10) */
#define MAX_ROUTES 16           /* topic indices of a bundle (bundle.BUNDLED: 5) */
/* a bundle's head (bundle._HEAD) and a record's (bundle._RECORD), little-endian */
#define BUNDLE_HEAD 16
#define RECORD_HEAD 14

/* What the thread uses. It lives apart from the Python object: a Relay collected while its
 * thread is still inside a send (a dead reader's port) leaves the state to the thread, which
 * frees it when the send returns. */
typedef struct {
    pthread_mutex_t mu;
    pthread_cond_t cv;
    item *ring;
    size_t cap, head, count;
    int running, idle, batch, exited;
    int gathering;                      /* the thread waits out the gather */
    int prompt;                         /* a prompt question is queued: the gather ends now */
    int abandoned;                      /* send nothing more: a stop timed out, or no Relay */
    int orphaned;                       /* the Relay is gone: the thread frees the state */
    long gather_ns;
    publish_fn fn;
    unsigned long long sent, dropped, failed, limited, prompted;
    int64_t busy_since_ns;              /* CLOCK_MONOTONIC when the current send began; 0 idle */
    int64_t rate_per_s;                 /* 0: no limit */
    int64_t burst;                      /* bucket size, whole messages */
    int64_t frozen_ns;                  /* the buckets' clock when frozen (tests); 0: real */
    bucket buckets[MAX_BUCKETS];
    int nbuckets;
    void *routes[MAX_ROUTES];
} relay_state;

typedef struct {
    PyObject_HEAD
    relay_state *s;
    pthread_t thread;
    int started;                        /* a thread was created and not yet joined */
    int joining;                        /* a stop() is waiting for it (one at a time) */
} Relay;

static int live_threads = 0;            /* relay threads running in the process (atomic) */

static int64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static void free_state(relay_state *s) {
    for (size_t i = 0; i < s->count; i++)
        free(s->ring[(s->head + i) % s->cap].data);
    free(s->ring);
    pthread_mutex_destroy(&s->mu);
    pthread_cond_destroy(&s->cv);
    free(s);
}

/* called with s->mu held: wait for work; after an idle wait, gather a burst for gather_ns
 * (CLOCK_MONOTONIC, the condition's clock), unless a prompt question or a stop ends it */
static void wait_for_work(relay_state *s) {
    if (s->count > 0 || !s->running)
        return;
    s->prompt = 0;                      /* the queue is empty: every prompt question was sent */
    s->idle = 1;
    while (s->running && s->count == 0)
        pthread_cond_wait(&s->cv, &s->mu);
    s->idle = 0;
    if (s->gather_ns > 0 && s->running) {
        int64_t until = now_ns() + s->gather_ns;
        struct timespec ts = {(time_t)(until / 1000000000LL), (long)(until % 1000000000LL)};
        s->gathering = 1;
        int rc = 0;                     /* spurious wake-ups: the same absolute deadline */
        while (s->running && !s->prompt && rc == 0)
            rc = pthread_cond_timedwait(&s->cv, &s->mu, &ts);
        s->gathering = 0;
        if (s->prompt)                  /* cut short, or not begun */
            s->prompted++;
    }
}

static void *loop(void *arg) {
    relay_state *s = (relay_state *)arg;
    rc_uint8_array msg;
    memset(&msg, 0, sizeof msg);
    sigset_t all;                       /* signals go to the Python threads, never here */
    sigfillset(&all);
    pthread_sigmask(SIG_BLOCK, &all, NULL);
    pthread_setname_np(pthread_self(), "biped_relay");  /* named in top -H, /proc/PID/task */
    if (s->batch) {
        struct sched_param sp = {0};
        pthread_setschedparam(pthread_self(), SCHED_BATCH, &sp);
    }
    pthread_mutex_lock(&s->mu);
    for (;;) {
        wait_for_work(s);
        if (s->count == 0 || s->abandoned)  /* stopped and all sent, or its writers may be gone */
            break;
        item it = s->ring[s->head];
        s->head = (s->head + 1) % s->cap;
        s->count--;
        s->busy_since_ns = now_ns();
        pthread_mutex_unlock(&s->mu);
        msg.buffer = it.data;
        msg.buffer_length = msg.buffer_capacity = it.len;
        int rc = s->fn(it.publisher, &msg, NULL);
        free(it.data);
        pthread_mutex_lock(&s->mu);
        s->busy_since_ns = 0;
        if (rc == 0) s->sent++; else s->failed++;
    }
    s->exited = 1;
    int orphaned = s->orphaned;
    pthread_mutex_unlock(&s->mu);
    if (orphaned)
        free_state(s);
    __atomic_sub_fetch(&live_threads, 1, __ATOMIC_SEQ_CST);
    return NULL;
}

static int Relay_init(Relay *r, PyObject *args, PyObject *kw) {
    static char *names[] = {"publish_fn", "capacity", "gather_s", "batch", NULL};
    unsigned long long fn;
    Py_ssize_t cap;
    double gather = 0.0;
    int batch = 0;
    if (r->s) {
        PyErr_SetString(PyExc_RuntimeError, "Relay is already initialised");
        return -1;
    }
    if (!PyArg_ParseTupleAndKeywords(args, kw, "Kn|dp", names, &fn, &cap, &gather, &batch))
        return -1;
    if (fn == 0 || cap < 1 || !(gather >= 0.0 && gather <= 60.0)) {
        PyErr_SetString(PyExc_ValueError, "Relay needs a publish function, capacity >= 1 and "
                        "0 <= gather_s <= 60");
        return -1;
    }
    relay_state *s = calloc(1, sizeof(relay_state));
    if (!s || !(s->ring = calloc((size_t)cap, sizeof(item)))) {
        free(s);
        PyErr_NoMemory();
        return -1;
    }
    s->cap = (size_t)cap;
    s->fn = (publish_fn)(uintptr_t)fn;
    s->gather_ns = (long)(gather * 1e9);
    s->batch = batch;
    s->burst = 1;
    s->running = 1;
    pthread_condattr_t ca;              /* the gather's deadline is on CLOCK_MONOTONIC */
    if (pthread_condattr_init(&ca) != 0 || pthread_condattr_setclock(&ca, CLOCK_MONOTONIC) != 0
        || pthread_cond_init(&s->cv, &ca) != 0) {
        free(s->ring);
        free(s);
        PyErr_SetString(PyExc_OSError, "Relay: no CLOCK_MONOTONIC condition variable");
        return -1;
    }
    pthread_condattr_destroy(&ca);
    pthread_mutex_init(&s->mu, NULL);
    __atomic_add_fetch(&live_threads, 1, __ATOMIC_SEQ_CST);
    if (pthread_create(&r->thread, NULL, loop, s) != 0) {
        __atomic_sub_fetch(&live_threads, 1, __ATOMIC_SEQ_CST);
        free_state(s);
        PyErr_SetString(PyExc_OSError, "Relay: pthread_create failed");
        return -1;
    }
    r->s = s;
    r->started = 1;
    return 0;
}

/* called with s->mu held: the buckets' clock */
static int64_t bucket_clock(const relay_state *s) {
    return s->frozen_ns ? s->frozen_ns : now_ns();
}

/* called with s->mu held: may `publisher` send one more message now (its token bucket; a
 * publisher without one, or rate 0: always). Tokens in units of 1e-9 message. */
static int admit(relay_state *s, void *publisher, int64_t now) {
    if (s->rate_per_s == 0)
        return 1;
    bucket *b = NULL;
    for (int i = 0; i < s->nbuckets; i++)
        if (s->buckets[i].publisher == publisher) { b = &s->buckets[i]; break; }
    if (!b)
        return 1;
    const int64_t full = s->burst * 1000000000LL;
    int64_t elapsed = now - b->last_ns;
    if (elapsed > 0) {                  /* refill: rate messages/s = rate * 1e-9 msg per ns */
        int64_t room = (full - b->tokens) / s->rate_per_s + 1;     /* ns to fill up */
        b->tokens = elapsed >= room ? full : b->tokens + elapsed * s->rate_per_s;
        if (b->tokens > full)
            b->tokens = full;
        b->last_ns = now;
    }
    if (b->tokens < 1000000000LL) {
        s->limited++;
        return 0;
    }
    b->tokens -= 1000000000LL;
    return 1;
}

/* called with s->mu held: every bucket full, as of now */
static void refill_all(relay_state *s) {
    int64_t now = bucket_clock(s);
    for (int i = 0; i < s->nbuckets; i++) {
        s->buckets[i].tokens = s->burst * 1000000000LL;
        s->buckets[i].last_ns = now;
    }
}

/* called with s->mu held: queue a copy of len bytes at buf for publisher; 0 when out of
 * memory (the message is then dropped and counted) */
static int enqueue(relay_state *s, void *publisher, const char *buf, size_t len) {
    uint8_t *copy = malloc(len ? len : 1);
    if (!copy) {
        s->dropped++;
        return 0;
    }
    memcpy(copy, buf, len);
    if (s->count == s->cap) {               /* full: drop the oldest, as a keep_last writer */
        free(s->ring[s->head].data);
        s->head = (s->head + 1) % s->cap;
        s->count--;
        s->dropped++;
    }
    item *slot = &s->ring[(s->head + s->count) % s->cap];
    slot->publisher = publisher;
    slot->len = len;
    slot->data = copy;
    s->count++;
    return 1;
}

/* called with s->mu held, after queueing: wake the thread once per burst, never while it sends */
static void wake(relay_state *s) {
    if (s->idle && s->count > 0) {
        s->idle = 0;
        pthread_cond_signal(&s->cv);
    }
}

static relay_state *state_of(Relay *r) {
    if (!r->s)
        PyErr_SetString(PyExc_RuntimeError, "Relay is not initialised");
    return r->s;
}

static PyObject *Relay_put(Relay *r, PyObject *const *args, Py_ssize_t n) {
    if (n != 2) {
        PyErr_SetString(PyExc_TypeError, "put(publisher_address, data) takes 2 arguments");
        return NULL;
    }
    relay_state *s = state_of(r);
    if (!s)
        return NULL;
    void *publisher = PyLong_AsVoidPtr(args[0]);
    if (!publisher) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "put: publisher address 0");
        return NULL;
    }
    char *buf;
    Py_ssize_t len;
    if (PyBytes_AsStringAndSize(args[1], &buf, &len) < 0)
        return NULL;
    pthread_mutex_lock(&s->mu);
    int queued = s->running && admit(s, publisher, bucket_clock(s))
                 && enqueue(s, publisher, buf, (size_t)len);
    wake(s);
    pthread_mutex_unlock(&s->mu);
    return PyBool_FromLong(queued);
}

static PyObject *Relay_route(Relay *r, PyObject *args) {
    int index;
    PyObject *address;
    if (!PyArg_ParseTuple(args, "iO", &index, &address))
        return NULL;
    relay_state *s = state_of(r);
    if (!s)
        return NULL;
    if (index < 0 || index >= MAX_ROUTES) {
        PyErr_Format(PyExc_ValueError, "route: topic index %d is not in [0, %d)", index, MAX_ROUTES);
        return NULL;
    }
    void *publisher = PyLong_AsVoidPtr(address);
    if (!publisher && PyErr_Occurred())
        return NULL;
    pthread_mutex_lock(&s->mu);
    s->routes[index] = publisher;
    pthread_mutex_unlock(&s->mu);
    Py_RETURN_NONE;
}

static PyObject *Relay_set_rate(Relay *r, PyObject *args) {
    long long rate, burst;
    if (!PyArg_ParseTuple(args, "LL", &rate, &burst))
        return NULL;
    relay_state *s = state_of(r);
    if (!s)
        return NULL;
    if (rate < 0 || rate > 1000000000LL || burst < 1 || burst > 1000000000LL) {
        PyErr_Format(PyExc_ValueError, "set_rate needs 0 <= rate <= 1e9 and 1 <= burst <= 1e9, "
                     "not rate %lld, burst %lld", rate, burst);
        return NULL;
    }
    pthread_mutex_lock(&s->mu);
    s->rate_per_s = (int64_t)rate;
    s->burst = (int64_t)burst;
    refill_all(s);                      /* every writer starts again with a whole burst */
    pthread_mutex_unlock(&s->mu);
    Py_RETURN_NONE;
}

static PyObject *Relay_limit(Relay *r, PyObject *address) {
    relay_state *s = state_of(r);
    if (!s)
        return NULL;
    void *publisher = PyLong_AsVoidPtr(address);
    if (!publisher) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "limit: publisher address 0");
        return NULL;
    }
    pthread_mutex_lock(&s->mu);
    int known = 0;
    for (int i = 0; i < s->nbuckets; i++)
        known |= s->buckets[i].publisher == publisher;
    int full = !known && s->nbuckets == MAX_BUCKETS;
    if (!known && !full) {
        bucket *b = &s->buckets[s->nbuckets++];
        b->publisher = publisher;
        b->tokens = s->burst * 1000000000LL;
        b->last_ns = bucket_clock(s);
    }
    pthread_mutex_unlock(&s->mu);
    if (full) {
        PyErr_Format(PyExc_ValueError, "limit: more than %d limited publishers", MAX_BUCKETS);
        return NULL;
    }
    Py_RETURN_NONE;
}

static PyObject *Relay_freeze_clock(Relay *r, PyObject *arg) {
    long long ns = PyLong_AsLongLong(arg);
    if (ns == -1 && PyErr_Occurred())
        return NULL;
    relay_state *s = state_of(r);
    if (!s)
        return NULL;
    if (ns < 0) {
        PyErr_SetString(PyExc_ValueError, "freeze_clock: ns >= 0 (0: the real clock)");
        return NULL;
    }
    pthread_mutex_lock(&s->mu);
    s->frozen_ns = (int64_t)ns;
    pthread_mutex_unlock(&s->mu);
    Py_RETURN_NONE;
}

static uint32_t le32(const unsigned char *p) {
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

/* Is d[0..len) a bundle (bundle.py's format: a std_msgs/UInt8MultiArray's CDR, encapsulation
 * CDR little-endian, no layout dims, then records, up to 3 bytes of padding after them)? The
 * end of its records in *end; 0 with a Python error when not. */
static int check_bundle(const unsigned char *d, Py_ssize_t len, const unsigned char **end) {
    static const unsigned char encapsulation[4] = {0, 1, 0, 0};
    if (len < BUNDLE_HEAD || memcmp(d, encapsulation, 4) != 0 || le32(d + 4) != 0
        || le32(d + 12) > (uint64_t)(len - BUNDLE_HEAD) || len - BUNDLE_HEAD - le32(d + 12) >= 4) {
        PyErr_Format(PyExc_ValueError, "put_bundle: %zd bytes are not a bundle", len);
        return 0;
    }
    const unsigned char *at = d + BUNDLE_HEAD;
    *end = at + le32(d + 12);
    while (at < *end) {
        if (*end - at < RECORD_HEAD || le32(at + 2) > (uint64_t)(*end - at - RECORD_HEAD)) {
            PyErr_Format(PyExc_ValueError, "put_bundle: a record cut at byte %zd", at - d);
            return 0;
        }
        at += RECORD_HEAD + le32(at + 2);
    }
    return 1;
}

/* called with s->mu held: queue the routed records of a checked bundle; the last record, when
 * its topic index is `question`, passes whatever its writer's rate (a question a controller
 * must answer: never thinned). How many were queued. */
static Py_ssize_t put_records(relay_state *s, const unsigned char *d, const unsigned char *end,
                              int question, int prompt) {
    int64_t now = bucket_clock(s);
    Py_ssize_t queued = 0;
    for (const unsigned char *at = d + BUNDLE_HEAD; at < end;) {
        unsigned index = (unsigned)at[0] | (unsigned)at[1] << 8;
        size_t size = le32(at + 2);
        void *publisher = index < MAX_ROUTES ? s->routes[index] : NULL;
        const unsigned char *next = at + RECORD_HEAD + size;
        int asked = next == end && (int)index == question;
        if (publisher && (asked || admit(s, publisher, now))) {
            int ok = enqueue(s, publisher, (const char *)at + RECORD_HEAD, size);
            queued += ok;
            if (ok && asked && prompt)
                s->prompt = 1;
        }
        at = next;
    }
    return queued;
}

static PyObject *Relay_put_bundle(Relay *r, PyObject *args) {
    PyObject *data;
    int question = -1, prompt = 0;
    if (!PyArg_ParseTuple(args, "O|ip", &data, &question, &prompt))
        return NULL;
    relay_state *s = state_of(r);
    if (!s)
        return NULL;
    char *buf;
    Py_ssize_t len;
    if (PyBytes_AsStringAndSize(data, &buf, &len) < 0)
        return NULL;
    const unsigned char *end;
    if (!check_bundle((const unsigned char *)buf, len, &end))
        return NULL;
    pthread_mutex_lock(&s->mu);
    Py_ssize_t queued = s->running ? put_records(s, (const unsigned char *)buf, end, question,
                                                 prompt) : 0;
    wake(s);
    if (s->prompt && s->gathering)      /* the gather ends now: a controller waits */
        pthread_cond_signal(&s->cv);
    pthread_mutex_unlock(&s->mu);
    return PyLong_FromSsize_t(queued);
}

static PyObject *Relay_stats(Relay *r, PyObject *unused) {
    relay_state *s = r->s;
    if (!s)
        return Py_BuildValue("{sisisisisisdsisi}", "sent", 0, "dropped", 0, "limited", 0,
                             "failed", 0, "queued", 0, "busy_s", 0.0, "prompted", 0,
                             "gathering", 0);
    pthread_mutex_lock(&s->mu);
    unsigned long long sent = s->sent, dropped = s->dropped, failed = s->failed;
    unsigned long long limited = s->limited, prompted = s->prompted;
    Py_ssize_t queued = (Py_ssize_t)s->count;
    int gathering = s->gathering;
    int64_t busy = s->busy_since_ns;
    pthread_mutex_unlock(&s->mu);
    double busy_s = busy ? (double)(now_ns() - busy) / 1e9 : 0.0;
    return Py_BuildValue("{sKsKsKsKsnsdsKsi}", "sent", sent, "dropped", dropped, "limited",
                         limited, "failed", failed, "queued", queued, "busy_s", busy_s,
                         "prompted", prompted, "gathering", gathering);
}

static PyObject *Relay_stop(Relay *r, PyObject *args) {
    double timeout = 1.0;
    if (!PyArg_ParseTuple(args, "|d", &timeout))
        return NULL;
    if (!r->started)
        Py_RETURN_TRUE;
    if (r->joining)                     /* another thread is in stop(): never join twice */
        Py_RETURN_FALSE;
    if (!(timeout >= 0.0))
        timeout = 0.0;
    if (timeout > 3600.0)
        timeout = 3600.0;
    r->joining = 1;
    relay_state *s = r->s;
    pthread_mutex_lock(&s->mu);
    s->running = 0;
    pthread_cond_signal(&s->cv);
    pthread_mutex_unlock(&s->mu);
    int joined;
    Py_BEGIN_ALLOW_THREADS
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    long long ns = (long long)ts.tv_nsec + (long long)(timeout * 1e9);
    ts.tv_sec += (time_t)(ns / 1000000000LL);
    ts.tv_nsec = (long)(ns % 1000000000LL);
    joined = pthread_timedjoin_np(r->thread, NULL, &ts) == 0;
    Py_END_ALLOW_THREADS
    r->joining = 0;
    if (joined) {
        r->started = 0;
    } else {        /* still inside a send: after it, nothing more (the writers may go) */
        pthread_mutex_lock(&s->mu);
        s->abandoned = 1;
        pthread_mutex_unlock(&s->mu);
    }
    return PyBool_FromLong(joined);
}

static void Relay_dealloc(Relay *r) {
    relay_state *s = r->s;
    if (s && r->started) {      /* a thread that was never joined: stop it, hand it the state */
        pthread_mutex_lock(&s->mu);
        s->orphaned = s->abandoned = 1;
        s->running = 0;
        pthread_cond_signal(&s->cv);
        int exited = s->exited;
        pthread_mutex_unlock(&s->mu);
        if (exited) {
            pthread_join(r->thread, NULL);
            free_state(s);
        } else {
            pthread_detach(r->thread);      /* it frees the state when its send returns */
        }
    } else if (s) {
        free_state(s);
    }
    Py_TYPE(r)->tp_free((PyObject *)r);
}

static PyMethodDef Relay_methods[] = {
    {"put", (PyCFunction)(void (*)(void))Relay_put, METH_FASTCALL,
     "put(publisher_address, data): queue a copy of the CDR bytes; False once stopped or over "
     "the publisher's rate"},
    {"set_rate", (PyCFunction)Relay_set_rate, METH_VARARGS,
     "set_rate(rate, burst): each limited publisher at most rate messages/s after a burst "
     "(rate 0: no limit); every bucket full again"},
    {"limit", (PyCFunction)Relay_limit, METH_O,
     "limit(publisher_address): give the publisher a token bucket (the others have no limit)"},
    {"freeze_clock", (PyCFunction)Relay_freeze_clock, METH_O,
     "freeze_clock(ns): the buckets' clock stands at ns (tests; 0: the real clock)"},
    {"route", (PyCFunction)Relay_route, METH_VARARGS,
     "route(index, publisher_address): the publisher of a bundle's topic index (0: none)"},
    {"put_bundle", (PyCFunction)Relay_put_bundle, METH_VARARGS,
     "put_bundle(data, question=-1, prompt=False): queue the routed records of a bundle's CDR "
     "bytes (the last one, if of topic index question, whatever the rate, and with prompt at "
     "once, not after the gather); how many were queued"},
    {"stats", (PyCFunction)Relay_stats, METH_NOARGS,
     "stats(): sent, dropped (queue full, or out of memory), limited (over the rate), failed "
     "(rcl error), queued, busy_s (current send), prompted (gathers cut short or skipped for a "
     "prompt question), gathering (1: in a gather)"},
    {"stop", (PyCFunction)Relay_stop, METH_VARARGS,
     "stop(timeout_s=1.0): send what is queued, end the thread; False when still sending"},
    {NULL, NULL, 0, NULL}
};

static PyTypeObject RelayType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "biped_sim.ros._relay.Relay",
    .tp_doc = "A thread that publishes queued CDR bytes without the GIL.",
    .tp_basicsize = sizeof(Relay),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Relay_init,
    .tp_dealloc = (destructor)Relay_dealloc,
    .tp_methods = Relay_methods,
};

static PyObject *relay_live_threads(PyObject *mod, PyObject *unused) {
    return PyLong_FromLong(__atomic_load_n(&live_threads, __ATOMIC_SEQ_CST));
}

static PyMethodDef module_methods[] = {
    {"live_threads", relay_live_threads, METH_NOARGS,
     "live_threads(): relay threads still running in the process (a stuck one included)"},
    {NULL, NULL, 0, NULL}
};

static struct PyModuleDef relay_module = {
    PyModuleDef_HEAD_INIT, "_relay", "The public relay's sending thread (see relay.py).", -1,
    module_methods, NULL, NULL, NULL, NULL
};

PyMODINIT_FUNC PyInit__relay(void) {
    if (PyType_Ready(&RelayType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&relay_module);
    if (!m)
        return NULL;
    Py_INCREF(&RelayType);
    if (PyModule_AddObject(m, "Relay", (PyObject *)&RelayType) < 0) {
        Py_DECREF(&RelayType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
