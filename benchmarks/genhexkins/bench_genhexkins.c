/* Times LinuxCNC's genhexkins module (the .so of a LinuxCNC install, loaded with dlopen) on the poses
 * that benchmarks/bench_genhexkins.py writes, and writes its results back for comparison.
 * Written for hexapod_ros; it contains no LinuxCNC code. One thread, gcc -O2.
 *
 * stdin (text): base joints 6x3, platform joints 6x3 (one point per line, mm),
 *               then N, then N lines "x y z a b c" (mm, degrees: EmcPose, rotation Rz(c) Ry(b) Rx(a)),
 *               then N lines of 6 leg lengths (mm) to solve FK for, then N lines of FK seeds (EmcPose).
 * argv: genhexkins.so path, output file for results (binary doubles: N*6 IK lengths, N*6 FK poses,
 *       N FK iteration counts, N FK status codes).
 * stdout: one JSON object with the timings. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef struct { double x, y, z; } PmCartesian;
typedef struct { PmCartesian tran; double a, b, c, u, v, w; } EmcPose; /* emcpos.h */
typedef unsigned long flags_t;                                        /* KINEMATICS_*_FLAGS */
typedef int (*kins_fwd_t)(const double *joints, EmcPose *pos, const flags_t *f, flags_t *i);
typedef int (*kins_inv_t)(const EmcPose *pos, double *joints, const flags_t *i, flags_t *f);

extern void *stand_in_pin(const char *name);

static double now(void) {
    struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static void set_f(const char *name, double v) {
    double *p = stand_in_pin(name);
    if (!p) { fprintf(stderr, "genhexkins pin %s not found\n", name); exit(3); }
    *p = v;
}

static int read_doubles(double *dst, size_t n) {
    for (size_t k = 0; k < n; k++) if (scanf("%lf", &dst[k]) != 1) return -1;
    return 0;
}

int main(int argc, char **argv) {
    if (argc < 3) { fprintf(stderr, "usage: %s genhexkins.so out.bin\n", argv[0]); return 2; }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 3; }
    int (*app_main)(void) = (int (*)(void))dlsym(lib, "rtapi_app_main");
    kins_fwd_t fwd = (kins_fwd_t)dlsym(lib, "kinematicsForward");
    kins_inv_t inv = (kins_inv_t)dlsym(lib, "kinematicsInverse");
    if (!app_main || !fwd || !inv) { fprintf(stderr, "genhexkins symbols missing\n"); return 3; }
    if (app_main() != 0) { fprintf(stderr, "genhexkins rtapi_app_main failed\n"); return 3; }

    double geo[36];
    if (read_doubles(geo, 36)) { fprintf(stderr, "bad geometry on stdin\n"); return 2; }
    char name[64];
    static const char axes[3] = {'x', 'y', 'z'};
    for (int i = 0; i < 6; i++)
        for (int j = 0; j < 3; j++) {
            snprintf(name, sizeof name, "genhexkins.base.%d.%c", i, axes[j]); set_f(name, geo[3 * i + j]);
            snprintf(name, sizeof name, "genhexkins.platform.%d.%c", i, axes[j]); set_f(name, geo[18 + 3 * i + j]);
        }
    int32_t *max_iter = stand_in_pin("genhexkins.limit-iterations");
    double *conv = stand_in_pin("genhexkins.convergence-criterion");
    double *max_err = stand_in_pin("genhexkins.max-error");
    int32_t *last_iter = stand_in_pin("genhexkins.last-iterations");
    if (!max_iter || !conv || !max_err || !last_iter) { fprintf(stderr, "genhexkins iteration pins missing\n"); return 3; }
    fprintf(stderr, "genhexkins defaults: limit-iterations %d, convergence-criterion %g, max-error %g\n",
            *max_iter, *conv, *max_err);
    *conv = 1e-9;   /* mm: the project's 1e-12 m */
    *max_iter = 120;
    *max_err = 500; /* mm */

    long n;
    if (scanf("%ld", &n) != 1 || n <= 0) { fprintf(stderr, "bad N\n"); return 2; }
    EmcPose *poses = calloc((size_t)n, sizeof *poses), *seeds = calloc((size_t)n, sizeof *seeds),
            *sol = calloc((size_t)n, sizeof *sol);
    double *legs_in = calloc((size_t)n * 6, sizeof(double)), *legs_out = calloc((size_t)n * 6, sizeof(double));
    double *iters = calloc((size_t)n, sizeof(double)), *status = calloc((size_t)n, sizeof(double));
    double v[6];
    for (long k = 0; k < n; k++) {
        if (read_doubles(v, 6)) { fprintf(stderr, "bad pose %ld\n", k); return 2; }
        poses[k].tran.x = v[0]; poses[k].tran.y = v[1]; poses[k].tran.z = v[2];
        poses[k].a = v[3]; poses[k].b = v[4]; poses[k].c = v[5];
    }
    if (read_doubles(legs_in, (size_t)n * 6)) { fprintf(stderr, "bad leg lengths\n"); return 2; }
    for (long k = 0; k < n; k++) {
        if (read_doubles(v, 6)) { fprintf(stderr, "bad seed %ld\n", k); return 2; }
        seeds[k].tran.x = v[0]; seeds[k].tran.y = v[1]; seeds[k].tran.z = v[2];
        seeds[k].a = v[3]; seeds[k].b = v[4]; seeds[k].c = v[5];
    }
    flags_t fflags = 0, iflags = 0;

    /* IK: best of 5 passes over the N poses */
    double best_ik = 1e30, sink = 0;
    for (int rep = 0; rep < 5; rep++) {
        double t0 = now();
        for (long k = 0; k < n; k++) inv(&poses[k], &legs_out[6 * k], &iflags, &fflags);
        double dt = now() - t0;
        if (dt < best_ik) best_ik = dt;
        sink += legs_out[0];
    }
    /* FK: best of 5 passes, each solve from its seed */
    double best_fk = 1e30;
    for (int rep = 0; rep < 5; rep++) {
        double t0 = now();
        for (long k = 0; k < n; k++) {
            sol[k] = seeds[k];
            status[k] = (double)fwd(&legs_in[6 * k], &sol[k], &fflags, &iflags);
            iters[k] = (double)*last_iter;
        }
        double dt = now() - t0;
        if (dt < best_fk) best_fk = dt;
    }
    FILE *out = fopen(argv[2], "wb");
    if (!out) { perror(argv[2]); return 3; }
    fwrite(legs_out, sizeof(double), (size_t)n * 6, out);
    for (long k = 0; k < n; k++) {
        double p[6] = {sol[k].tran.x, sol[k].tran.y, sol[k].tran.z, sol[k].a, sol[k].b, sol[k].c};
        fwrite(p, sizeof(double), 6, out);
    }
    fwrite(iters, sizeof(double), (size_t)n, out);
    fwrite(status, sizeof(double), (size_t)n, out);
    fclose(out);
    printf("{\"poses\": %ld, \"ik_poses_per_s\": %.6g, \"fk_solves_per_s\": %.6g, \"fk_single_solve_us\": %.6g, "
           "\"sink\": %.3g}\n", n, (double)n / best_ik, (double)n / best_fk, 1e6 * best_fk / (double)n, sink);
    return 0;
}
