/* A stand-in for the parts of LinuxCNC's HAL and RTAPI that the genhexkins kinematics module calls
 * when it is loaded (rtapi_app_main) and run, so that the module of a LinuxCNC install can be called
 * from a plain C benchmark without a running HAL. Written for hexapod_ros's benchmark; it contains no
 * LinuxCNC code: pins are named slots of zeroed memory that the benchmark reads and writes by name.
 * Build: see benchmarks/bench_genhexkins.py (gcc -O2 -shared -fPIC). */
#include <stdarg.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAX_PINS 256
typedef union { double f; int32_t s; uint32_t u; bool b; } slot_t;
static char pin_names[MAX_PINS][48];
static slot_t *pin_slots[MAX_PINS];
static int n_pins = 0;

static void *new_pin(const char *name) {
    if (n_pins >= MAX_PINS) return NULL;
    snprintf(pin_names[n_pins], sizeof pin_names[0], "%s", name);
    pin_slots[n_pins] = calloc(1, sizeof(slot_t));
    return pin_slots[n_pins++];
}

static int pin_vf(void **ptr, const char *fmt, va_list ap) {
    char name[48];
    vsnprintf(name, sizeof name, fmt, ap);
    *ptr = new_pin(name);
    return *ptr ? 0 : -1;
}

/* hal.h: int hal_pin_<type>_newf(hal_pin_dir_t dir, hal_<type>_t **data_ptr_addr, int comp_id, const char *fmt, ...) */
int hal_pin_float_newf(int dir, void **p, int comp, const char *fmt, ...) {
    (void)dir; (void)comp; va_list ap; va_start(ap, fmt); int r = pin_vf(p, fmt, ap); va_end(ap); return r;
}
int hal_pin_bit_newf(int dir, void **p, int comp, const char *fmt, ...) {
    (void)dir; (void)comp; va_list ap; va_start(ap, fmt); int r = pin_vf(p, fmt, ap); va_end(ap); return r;
}
int hal_pin_u32_newf(int dir, void **p, int comp, const char *fmt, ...) {
    (void)dir; (void)comp; va_list ap; va_start(ap, fmt); int r = pin_vf(p, fmt, ap); va_end(ap); return r;
}
/* hal.h: int hal_pin_<type>_new(const char *name, hal_pin_dir_t dir, hal_<type>_t **data_ptr_addr, int comp_id) */
int hal_pin_s32_new(const char *name, int dir, void **p, int comp) {
    (void)dir; (void)comp; *p = new_pin(name); return *p ? 0 : -1;
}
int hal_pin_bit_new(const char *name, int dir, void **p, int comp) {
    (void)dir; (void)comp; *p = new_pin(name); return *p ? 0 : -1;
}
int hal_init(const char *name) { (void)name; return 1; }
int hal_ready(int comp) { (void)comp; return 0; }
int hal_exit(int comp) { (void)comp; return 0; }
void *hal_malloc(long size) { return calloc(1, (size_t)size); }
void rtapi_print(const char *fmt, ...) {
    va_list ap; va_start(ap, fmt); vfprintf(stderr, fmt, ap); va_end(ap);
}
void rtapi_print_msg(int level, const char *fmt, ...) {
    (void)level; va_list ap; va_start(ap, fmt); vfprintf(stderr, fmt, ap); va_end(ap);
}

/* The benchmark's access to the pins, by name. */
void *stand_in_pin(const char *name) {
    for (int i = 0; i < n_pins; i++) if (strcmp(pin_names[i], name) == 0) return pin_slots[i];
    return NULL;
}
int stand_in_pin_count(void) { return n_pins; }
const char *stand_in_pin_name(int i) { return (i >= 0 && i < n_pins) ? pin_names[i] : NULL; }
