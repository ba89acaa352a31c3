/*
 * failpoint.so: an LD_PRELOAD shim that counts, fails or kills at the N-th I/O call that
 * writes under a directory, whoever makes the call: Python, pyarrow's C++ Parquet writer,
 * the Rerun SDK (Rust), SQLite under Optuna. Built by tests/faults/conftest.py with `cc`.
 *
 * Interposed (the libc entry points a dynamically linked library calls through its PLT):
 *   write    write pwrite pwrite64 writev pwritev pwritev64 pwritev2 pwritev64v2
 *            sendfile sendfile64 copy_file_range (the output fd)
 *   truncate ftruncate ftruncate64 truncate truncate64 fallocate fallocate64
 *            posix_fallocate posix_fallocate64
 *   fsync    fsync fdatasync sync_file_range syncfs
 *   rename   rename renameat renameat2 (either path under the directory)
 *   mkdir    mkdir mkdirat (only when the directory does not exist yet: mkdir of an existing
 *            one says EEXIST before anything can fail)
 *   create   open open64 openat openat64 creat creat64 with O_CREAT, only when the file does
 *            not exist yet (opening an existing file allocates nothing)
 *   remove   unlink unlinkat rmdir
 *   chmod    chmod fchmod fchmodat
 * A call counts when its path (made absolute from the working directory or the dirfd, "."
 * and ".." resolved) or its fd (/proc/self/fd/N) is under one of the prefixes; pipes,
 * sockets, terminals and files elsewhere never count. glibc's internal calls (stdio's
 * fwrite) do not go through the PLT and are not seen; the stack writes none under the data
 * directory (checked against `strace -f -y` by tests/faults/test_shim.py).
 *
 * Environment (read when the library is loaded):
 *   FAILPOINT_DIR      colon-separated directories (or, ending in '*', raw path prefixes)
 *   FAILPOINT_MODE     count (default) | fail | kill
 *   FAILPOINT_KINDS    comma-separated kinds above, or "any" (default: write,truncate,fsync,
 *                      rename,mkdir,create: the calls that can meet a full disk)
 *   FAILPOINT_N        the counted call (1-based) that fails or kills
 *   FAILPOINT_ERRNO    ENOSPC | EIO | EACCES | EROFS | EDQUOT | a number (default ENOSPC)
 *   FAILPOINT_PERSIST  1: every counted call after the N-th under the same prefix fails too,
 *                      but removals and chmod (a disk that stays full); 0 (default): only
 *                      the N-th (a transient error)
 *   FAILPOINT_MATCH    only calls on a path that holds this string count (say "/.journal/")
 *   FAILPOINT_SCOPE    root (default) | others | all: which processes act (all count). The
 *                      root is the first process that loads the shim (it sets
 *                      FAILPOINT_ROOT to its pid, which every child inherits); a fork's
 *                      child and any process exec'd below the root are "others", and each
 *                      counts from zero on its own (the process pool's forkserver and its
 *                      workers inherit LD_PRELOAD).
 *   FAILPOINT_REPORT   a directory (outside FAILPOINT_DIR) for what the shim tells:
 *                        counts.PID  one line, kept current: pid, root, the count per kind
 *                        hits        one line per call failed or killed at
 *                        trace.PID   with FAILPOINT_TRACE=1: every counted call
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/sendfile.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/uio.h>
#include <unistd.h>

enum kind { K_WRITE, K_TRUNCATE, K_FSYNC, K_RENAME, K_MKDIR, K_CREATE, K_REMOVE, K_CHMOD, NKINDS };
static const char *const KIND_NAMES[NKINDS] = {
    "write", "truncate", "fsync", "rename", "mkdir", "create", "remove", "chmod",
};
enum mode { M_OFF, M_COUNT, M_FAIL, M_KILL };
/* The kinds a persistent failure goes on failing: a full disk still lets a file be removed. */
#define PERSISTENT                                                                           \
    ((1u << K_WRITE) | (1u << K_TRUNCATE) | (1u << K_FSYNC) | (1u << K_RENAME) |             \
     (1u << K_MKDIR) | (1u << K_CREATE))

#define MAX_PREFIXES 8
static char prefixes[MAX_PREFIXES][PATH_MAX];
static size_t prefix_len[MAX_PREFIXES];
static int prefix_raw[MAX_PREFIXES]; /* a raw string prefix, not a directory */
static int nprefixes;

static enum mode mode = M_OFF;
static unsigned kinds_mask;
static long target_n;
static int fail_errno = ENOSPC;
static int persist;
static int scope_root = 1, scope_others;
static int is_root;
static char report_dir[PATH_MAX];
static int trace;
static char match[PATH_MAX]; /* only paths holding this count, when set */
static int counts_fd = -1;

static long counts[NKINDS];
static long counted; /* calls of the selected kinds */
static int failed_prefix; /* 1 + the prefix the N-th call was under, once failed */
static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;

/* --- the real functions ------------------------------------------------------------------ */

#define REAL(name, ret, ...)                                                                 \
    static ret (*real_##name)(__VA_ARGS__);                                                  \
    static void resolve_##name(void) {                                                       \
        if (!real_##name) real_##name = (ret(*)(__VA_ARGS__))dlsym(RTLD_NEXT, #name);        \
    }

REAL(write, ssize_t, int, const void *, size_t)
REAL(pwrite, ssize_t, int, const void *, size_t, off_t)
REAL(pwrite64, ssize_t, int, const void *, size_t, off_t)
REAL(writev, ssize_t, int, const struct iovec *, int)
REAL(pwritev, ssize_t, int, const struct iovec *, int, off_t)
REAL(pwritev64, ssize_t, int, const struct iovec *, int, off_t)
REAL(pwritev2, ssize_t, int, const struct iovec *, int, off_t, int)
REAL(pwritev64v2, ssize_t, int, const struct iovec *, int, off_t, int)
REAL(sendfile, ssize_t, int, int, off_t *, size_t)
REAL(sendfile64, ssize_t, int, int, off_t *, size_t)
REAL(copy_file_range, ssize_t, int, off_t *, int, off_t *, size_t, unsigned int)
REAL(ftruncate, int, int, off_t)
REAL(ftruncate64, int, int, off_t)
REAL(truncate, int, const char *, off_t)
REAL(truncate64, int, const char *, off_t)
REAL(fallocate, int, int, int, off_t, off_t)
REAL(fallocate64, int, int, int, off_t, off_t)
REAL(posix_fallocate, int, int, off_t, off_t)
REAL(posix_fallocate64, int, int, off_t, off_t)
REAL(fsync, int, int)
REAL(fdatasync, int, int)
REAL(sync_file_range, int, int, off_t, off_t, unsigned int)
REAL(syncfs, int, int)
REAL(rename, int, const char *, const char *)
REAL(renameat, int, int, const char *, int, const char *)
REAL(renameat2, int, int, const char *, int, const char *, unsigned int)
REAL(mkdir, int, const char *, mode_t)
REAL(mkdirat, int, int, const char *, mode_t)
REAL(open, int, const char *, int, ...)
REAL(open64, int, const char *, int, ...)
REAL(openat, int, int, const char *, int, ...)
REAL(openat64, int, int, const char *, int, ...)
REAL(creat, int, const char *, mode_t)
REAL(creat64, int, const char *, mode_t)
REAL(unlink, int, const char *)
REAL(unlinkat, int, int, const char *, int)
REAL(rmdir, int, const char *)
REAL(chmod, int, const char *, mode_t)
REAL(fchmod, int, int, mode_t)
REAL(fchmodat, int, int, const char *, mode_t, int)

/* --- paths ------------------------------------------------------------------------------- */

/* Resolve "." and ".." and repeated slashes of an absolute path, in place. */
static void normalize(char *path) {
    char out[PATH_MAX * 2];
    size_t n = 0;
    const char *p = path;
    while (*p) {
        while (*p == '/') p++;
        if (!*p) break;
        const char *end = strchr(p, '/');
        size_t len = end ? (size_t)(end - p) : strlen(p);
        if (len == 1 && p[0] == '.') {
        } else if (len == 2 && p[0] == '.' && p[1] == '.') {
            while (n > 0 && out[n - 1] != '/') n--;
            if (n > 0) n--; /* the slash */
        } else if (n + 1 + len < sizeof out) {
            out[n++] = '/';
            memcpy(out + n, p, len);
            n += len;
        }
        p += len;
    }
    if (n == 0) out[n++] = '/';
    out[n] = 0;
    strncpy(path, out, PATH_MAX - 1);
    path[PATH_MAX - 1] = 0;
}

static int fd_path(int fd, char *buf, size_t size) {
    char link[64];
    snprintf(link, sizeof link, "/proc/self/fd/%d", fd);
    ssize_t n = readlink(link, buf, size - 1);
    if (n < 0) return -1;
    buf[n] = 0;
    return 0;
}

/* ``path`` (relative to ``dirfd``) as an absolute, normalized path; 0 on success. */
static int absolute(int dirfd, const char *path, char *buf) {
    if (!path) return -1;
    char base[PATH_MAX];
    if (path[0] == '/') {
        base[0] = 0;
    } else if (dirfd == AT_FDCWD) {
        if (!getcwd(base, sizeof base)) return -1;
    } else if (fd_path(dirfd, base, sizeof base) != 0) {
        return -1;
    }
    if (snprintf(buf, PATH_MAX, "%s/%s", base, path) >= PATH_MAX) return -1;
    normalize(buf);
    return 0;
}

/* 1 + the index of the prefix ``abs`` is under, or 0. */
static int under(const char *abs) {
    for (int i = 0; i < nprefixes; i++) {
        if (strncmp(abs, prefixes[i], prefix_len[i]) != 0) continue;
        if (prefix_raw[i]) return i + 1;
        char next = abs[prefix_len[i]];
        if (next == 0 || next == '/' || next == ' ') return i + 1; /* ' ': "(deleted)" */
    }
    return 0;
}

static int fd_under(int fd, char *buf) {
    if (fd < 0 || fd_path(fd, buf, PATH_MAX) != 0 || buf[0] != '/') return 0;
    return under(buf);
}

static int path_under(int dirfd, const char *path, char *buf) {
    return absolute(dirfd, path, buf) == 0 && under(buf);
}

static int exists(int dirfd, const char *path) {
    struct stat st;
    return fstatat(dirfd, path, &st, AT_SYMLINK_NOFOLLOW) == 0;
}

/* --- reporting --------------------------------------------------------------------------- */

static void put(int fd, const char *text) {
    resolve_write();
    size_t left = strlen(text);
    while (left) {
        ssize_t n = real_write(fd, text, left);
        if (n <= 0) return;
        text += n;
        left -= (size_t)n;
    }
}

static int report_open(const char *name, int flags) {
    if (!report_dir[0]) return -1;
    char path[PATH_MAX + 64];
    snprintf(path, sizeof path, "%s/%s", report_dir, name);
    resolve_open();
    return real_open(path, flags | O_CLOEXEC, 0644);
}

static void write_counts(void) {
    if (counts_fd < 0) {
        char name[64];
        snprintf(name, sizeof name, "counts.%d", (int)getpid());
        counts_fd = report_open(name, O_WRONLY | O_CREAT | O_TRUNC);
        if (counts_fd < 0) return;
    }
    char line[512];
    int n = snprintf(line, sizeof line, "pid=%d root=%d", (int)getpid(), is_root);
    for (int k = 0; k < NKINDS; k++)
        n += snprintf(line + n, sizeof line - (size_t)n, " %s=%ld", KIND_NAMES[k], counts[k]);
    snprintf(line + n, sizeof line - (size_t)n, "\n");
    resolve_pwrite();
    real_pwrite(counts_fd, line, strlen(line), 0); /* the line only grows: no stale tail */
}

static void note(const char *name, const char *what, int k, long n, const char *path) {
    int fd = report_open(name, O_WRONLY | O_CREAT | O_APPEND);
    if (fd < 0) return;
    char line[PATH_MAX + 256];
    snprintf(line, sizeof line, "pid=%d root=%d %s %s n=%ld kind_n=%ld errno=%d %s\n",
             (int)getpid(), is_root, what, KIND_NAMES[k], n, counts[k], fail_errno, path);
    put(fd, line);
    close(fd);
}

/* --- the decision ------------------------------------------------------------------------ */

/* A counted call of kind ``k`` on ``path``: 0 to go on, -1 (errno set) to fail it. */
static int decide(int k, const char *path) {
    if (match[0] && !strstr(path, match)) return 0;
    int in_scope = is_root ? scope_root : scope_others;
    int saved = errno;
    pthread_mutex_lock(&lock);
    counts[k]++;
    long n = 0;
    int act = 0;
    if (kinds_mask & (1u << k)) {
        n = ++counted;
        /* A persistent failure stays on the file system of the N-th call's prefix (a full
         * data directory is not a full /dev/shm). */
        if (!in_scope) {
        } else if (mode == M_FAIL && n == target_n) {
            act = 1, failed_prefix = under(path);
        } else if (mode == M_FAIL && persist && n > target_n && (1u << k) & PERSISTENT &&
                   under(path) == failed_prefix) {
            act = 1;
        } else if (mode == M_KILL && n == target_n) {
            act = 2;
        }
    }
    if (report_dir[0]) {
        write_counts();
        if (trace) {
            char name[64];
            snprintf(name, sizeof name, "trace.%d", (int)getpid());
            note(name, act == 1 ? "FAIL" : act == 2 ? "KILL" : "call", k, n, path);
        }
        if (act) note("hits", act == 1 ? "fail" : "kill", k, n, path);
    }
    pthread_mutex_unlock(&lock);
    if (act == 2) {
        kill(getpid(), SIGKILL);
        for (;;) pause();
    }
    if (act == 1) {
        errno = fail_errno;
        return -1;
    }
    errno = saved;
    return 0;
}

static int on_fd(int k, int fd) {
    if (mode == M_OFF) return 0;
    char buf[PATH_MAX];
    if (!fd_under(fd, buf)) return 0;
    return decide(k, buf);
}

static int on_path(int k, int dirfd, const char *path) {
    if (mode == M_OFF) return 0;
    char buf[PATH_MAX];
    if (!path_under(dirfd, path, buf)) return 0;
    return decide(k, buf);
}

/* --- set-up ------------------------------------------------------------------------------ */

static int errno_named(const char *s) {
    if (!s || !*s) return ENOSPC;
    if (!strcmp(s, "ENOSPC")) return ENOSPC;
    if (!strcmp(s, "EIO")) return EIO;
    if (!strcmp(s, "EACCES")) return EACCES;
    if (!strcmp(s, "EROFS")) return EROFS;
    if (!strcmp(s, "EDQUOT")) return EDQUOT;
    if (!strcmp(s, "EPERM")) return EPERM;
    return atoi(s);
}

static void forked_child(void) {
    is_root = 0;
    memset(counts, 0, sizeof counts);
    counted = 0;
    counts_fd = -1; /* the parent's file is the parent's */
    pthread_mutex_init(&lock, NULL);
}

__attribute__((constructor)) static void setup(void) {
    const char *dirs = getenv("FAILPOINT_DIR");
    if (!dirs || !*dirs) return;
    char copy[PATH_MAX * MAX_PREFIXES];
    strncpy(copy, dirs, sizeof copy - 1);
    copy[sizeof copy - 1] = 0;
    for (char *save = NULL, *d = strtok_r(copy, ":", &save); d && nprefixes < MAX_PREFIXES;
         d = strtok_r(NULL, ":", &save)) {
        size_t len = strlen(d);
        int raw = len && d[len - 1] == '*';
        if (raw) d[--len] = 0;
        char resolved[PATH_MAX];
        if (!raw && realpath(d, resolved)) d = resolved; /* as getcwd and /proc give it */
        snprintf(prefixes[nprefixes], PATH_MAX, "%s", d);
        if (!raw) normalize(prefixes[nprefixes]);
        prefix_len[nprefixes] = strlen(prefixes[nprefixes]);
        prefix_raw[nprefixes] = raw;
        nprefixes++;
    }
    const char *m = getenv("FAILPOINT_MODE");
    mode = (!m || !*m || !strcmp(m, "count")) ? M_COUNT
           : !strcmp(m, "fail")               ? M_FAIL
           : !strcmp(m, "kill")               ? M_KILL
                                              : M_COUNT;
    const char *k = getenv("FAILPOINT_KINDS");
    if (!k || !*k) k = "write,truncate,fsync,rename,mkdir,create";
    if (!strcmp(k, "any")) {
        kinds_mask = (1u << NKINDS) - 1;
    } else {
        for (int i = 0; i < NKINDS; i++) {
            const char *at = strstr(k, KIND_NAMES[i]);
            size_t len = strlen(KIND_NAMES[i]);
            while (at) {
                if ((at == k || at[-1] == ',') && (at[len] == 0 || at[len] == ',')) {
                    kinds_mask |= 1u << i;
                    break;
                }
                at = strstr(at + 1, KIND_NAMES[i]);
            }
        }
    }
    const char *n = getenv("FAILPOINT_N");
    target_n = n ? atol(n) : 0;
    fail_errno = errno_named(getenv("FAILPOINT_ERRNO"));
    const char *p = getenv("FAILPOINT_PERSIST");
    persist = p && !strcmp(p, "1");
    const char *s = getenv("FAILPOINT_SCOPE");
    if (s && !strcmp(s, "others")) scope_root = 0, scope_others = 1;
    if (s && !strcmp(s, "all")) scope_root = 1, scope_others = 1;
    const char *r = getenv("FAILPOINT_REPORT");
    if (r) strncpy(report_dir, r, sizeof report_dir - 1);
    const char *w = getenv("FAILPOINT_MATCH");
    if (w) snprintf(match, sizeof match, "%s", w);
    const char *t = getenv("FAILPOINT_TRACE");
    trace = t && !strcmp(t, "1");
    const char *root = getenv("FAILPOINT_ROOT");
    if (!root || !*root) {
        char pid[32];
        snprintf(pid, sizeof pid, "%d", (int)getpid());
        setenv("FAILPOINT_ROOT", pid, 1); /* before Python reads the environment */
        is_root = 1;
    } else {
        is_root = atoi(root) == (int)getpid();
    }
    pthread_atfork(NULL, NULL, forked_child);
}

/* --- the interposed calls ---------------------------------------------------------------- */

#define FD_CALL(k, fd, name, ...)                                                            \
    do {                                                                                     \
        resolve_##name();                                                                    \
        if (on_fd(k, fd)) return -1;                                                         \
        return real_##name(__VA_ARGS__);                                                     \
    } while (0)

ssize_t write(int fd, const void *b, size_t n) { FD_CALL(K_WRITE, fd, write, fd, b, n); }
ssize_t pwrite(int fd, const void *b, size_t n, off_t o) { FD_CALL(K_WRITE, fd, pwrite, fd, b, n, o); }
ssize_t pwrite64(int fd, const void *b, size_t n, off_t o) { FD_CALL(K_WRITE, fd, pwrite64, fd, b, n, o); }
ssize_t writev(int fd, const struct iovec *v, int c) { FD_CALL(K_WRITE, fd, writev, fd, v, c); }
ssize_t pwritev(int fd, const struct iovec *v, int c, off_t o) { FD_CALL(K_WRITE, fd, pwritev, fd, v, c, o); }
ssize_t pwritev64(int fd, const struct iovec *v, int c, off_t o) { FD_CALL(K_WRITE, fd, pwritev64, fd, v, c, o); }
ssize_t pwritev2(int fd, const struct iovec *v, int c, off_t o, int f) { FD_CALL(K_WRITE, fd, pwritev2, fd, v, c, o, f); }
ssize_t pwritev64v2(int fd, const struct iovec *v, int c, off_t o, int f) { FD_CALL(K_WRITE, fd, pwritev64v2, fd, v, c, o, f); }
ssize_t sendfile(int out, int in, off_t *o, size_t n) { FD_CALL(K_WRITE, out, sendfile, out, in, o, n); }
ssize_t sendfile64(int out, int in, off_t *o, size_t n) { FD_CALL(K_WRITE, out, sendfile64, out, in, o, n); }
ssize_t copy_file_range(int in, off_t *io, int out, off_t *oo, size_t n, unsigned int f) {
    FD_CALL(K_WRITE, out, copy_file_range, in, io, out, oo, n, f);
}
int ftruncate(int fd, off_t n) { FD_CALL(K_TRUNCATE, fd, ftruncate, fd, n); }
int ftruncate64(int fd, off_t n) { FD_CALL(K_TRUNCATE, fd, ftruncate64, fd, n); }
int fallocate(int fd, int m, off_t o, off_t n) { FD_CALL(K_TRUNCATE, fd, fallocate, fd, m, o, n); }
int fallocate64(int fd, int m, off_t o, off_t n) { FD_CALL(K_TRUNCATE, fd, fallocate64, fd, m, o, n); }
int fsync(int fd) { FD_CALL(K_FSYNC, fd, fsync, fd); }
int fdatasync(int fd) { FD_CALL(K_FSYNC, fd, fdatasync, fd); }
int sync_file_range(int fd, off_t o, off_t n, unsigned int f) { FD_CALL(K_FSYNC, fd, sync_file_range, fd, o, n, f); }
int syncfs(int fd) { FD_CALL(K_FSYNC, fd, syncfs, fd); }
int fchmod(int fd, mode_t m) { FD_CALL(K_CHMOD, fd, fchmod, fd, m); }

/* posix_fallocate returns the error number instead of setting errno. */
int posix_fallocate(int fd, off_t o, off_t n) {
    resolve_posix_fallocate();
    if (on_fd(K_TRUNCATE, fd)) return errno;
    return real_posix_fallocate(fd, o, n);
}
int posix_fallocate64(int fd, off_t o, off_t n) {
    resolve_posix_fallocate64();
    if (on_fd(K_TRUNCATE, fd)) return errno;
    return real_posix_fallocate64(fd, o, n);
}

#define PATH_CALL(k, dirfd, path, name, ...)                                                 \
    do {                                                                                     \
        resolve_##name();                                                                    \
        if (on_path(k, dirfd, path)) return -1;                                              \
        return real_##name(__VA_ARGS__);                                                     \
    } while (0)

int truncate(const char *p, off_t n) { PATH_CALL(K_TRUNCATE, AT_FDCWD, p, truncate, p, n); }
int truncate64(const char *p, off_t n) { PATH_CALL(K_TRUNCATE, AT_FDCWD, p, truncate64, p, n); }
int unlink(const char *p) { PATH_CALL(K_REMOVE, AT_FDCWD, p, unlink, p); }
int unlinkat(int d, const char *p, int f) { PATH_CALL(K_REMOVE, d, p, unlinkat, d, p, f); }
int rmdir(const char *p) { PATH_CALL(K_REMOVE, AT_FDCWD, p, rmdir, p); }
int chmod(const char *p, mode_t m) { PATH_CALL(K_CHMOD, AT_FDCWD, p, chmod, p, m); }
int fchmodat(int d, const char *p, mode_t m, int f) { PATH_CALL(K_CHMOD, d, p, fchmodat, d, p, m, f); }

static int on_rename(int olddir, const char *old, int newdir, const char *new) {
    if (mode == M_OFF) return 0;
    char buf[PATH_MAX];
    if (path_under(newdir, new, buf) || path_under(olddir, old, buf)) return decide(K_RENAME, buf);
    return 0;
}

int rename(const char *o, const char *n) {
    resolve_rename();
    if (on_rename(AT_FDCWD, o, AT_FDCWD, n)) return -1;
    return real_rename(o, n);
}
int renameat(int od, const char *o, int nd, const char *n) {
    resolve_renameat();
    if (on_rename(od, o, nd, n)) return -1;
    return real_renameat(od, o, nd, n);
}
int renameat2(int od, const char *o, int nd, const char *n, unsigned int f) {
    resolve_renameat2();
    if (on_rename(od, o, nd, n)) return -1;
    return real_renameat2(od, o, nd, n, f);
}

/* A creation: the entry does not exist and its parent does (else the call fails with EEXIST
 * or ENOENT, whatever the disk: no point failing it otherwise). */
static int on_create(int k, int dirfd, const char *path) {
    if (mode == M_OFF) return 0;
    char buf[PATH_MAX];
    if (!path_under(dirfd, path, buf) || exists(AT_FDCWD, buf)) return 0;
    char *slash = strrchr(buf, '/');
    if (slash && slash != buf) {
        *slash = 0;
        int parent = exists(AT_FDCWD, buf);
        *slash = '/';
        if (!parent) return 0;
    }
    return decide(k, buf);
}

int mkdir(const char *p, mode_t m) {
    resolve_mkdir();
    if (on_create(K_MKDIR, AT_FDCWD, p)) return -1;
    return real_mkdir(p, m);
}
int mkdirat(int d, const char *p, mode_t m) {
    resolve_mkdirat();
    if (on_create(K_MKDIR, d, p)) return -1;
    return real_mkdirat(d, p, m);
}

#define OPEN_CALL(name, dirfd, path, ...)                                                    \
    do {                                                                                     \
        mode_t m = 0;                                                                        \
        if (flags & (O_CREAT | __O_TMPFILE)) {                                               \
            va_list ap;                                                                      \
            va_start(ap, flags);                                                             \
            m = (mode_t)va_arg(ap, int);                                                     \
            va_end(ap);                                                                      \
            if (on_create(K_CREATE, dirfd, path)) return -1;                                 \
        }                                                                                    \
        resolve_##name();                                                                    \
        return real_##name(__VA_ARGS__, m);                                                  \
    } while (0)

int open(const char *p, int flags, ...) { OPEN_CALL(open, AT_FDCWD, p, p, flags); }
int open64(const char *p, int flags, ...) { OPEN_CALL(open64, AT_FDCWD, p, p, flags); }
int openat(int d, const char *p, int flags, ...) { OPEN_CALL(openat, d, p, d, p, flags); }
int openat64(int d, const char *p, int flags, ...) { OPEN_CALL(openat64, d, p, d, p, flags); }
int creat(const char *p, mode_t m) {
    resolve_creat();
    if (on_create(K_CREATE, AT_FDCWD, p)) return -1;
    return real_creat(p, m);
}
int creat64(const char *p, mode_t m) {
    resolve_creat64();
    if (on_create(K_CREATE, AT_FDCWD, p)) return -1;
    return real_creat64(p, m);
}
