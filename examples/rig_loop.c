/* A fixed-period control loop on Linux around a controller exported by ehss (docs/export.md).

   Build and run (the I/O stub below is ehss's own plant, exported with --plant, so the loop
   runs as it would on the rig, in real time):

     ehss export paper --controller C1 --out out/c1 --plant
     cc -std=c99 -pedantic -Wall -Wextra -Werror -O2 -ffp-contract=off \
        -D_POSIX_C_SOURCE=200809L -I out/c1/c examples/rig_loop.c out/c1/c/ehss_c1.c \
        out/c1/c/ehss_paper_plant.c -lm -o rig_loop
     ./rig_loop 20000        # samples (2 s at Ts = 0.1 ms); 0 or nothing: run until Ctrl-C

   On the rig, replace io_open/io_read/io_write by your drivers (an ADC/encoder read, a DAC
   write, an EtherCAT process image …) and drop the plant.  For real-time behaviour run it
   under PREEMPT_RT with a real-time priority and locked memory, e.g.
   `chrt -f 80 ./rig_loop` after `mlockall(MCL_CURRENT | MCL_FUTURE)` (not done here, so that
   the example runs unprivileged).  The controller's code itself allocates nothing, keeps no
   global state and does no I/O; everything it needs is in `p` and `s`. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "ehss_c1.h"
#include "ehss_paper_plant.h"

/* ---- the I/O stub: replace with your rig's I/O ----------------------------------------- */

typedef struct {
    ehss_paper_plant_params_t pp;  /* stand-in for the rig: ehss's plant */
    ehss_paper_plant_state_t ps;
} io_t;

static int io_open(io_t *io)
{
    ehss_paper_plant_default_params(&io->pp);
    ehss_paper_plant_init(&io->ps, &io->pp);
    return 0;
}

/* the measurements of this sample: y (m), v (m/s), P1, P2 (Pa) */
static void io_read(io_t *io, double meas[4])
{
    ehss_paper_plant_measure(&io->ps, &io->pp, NULL, meas);
}

/* the valve command (V), held until the next write */
static void io_write(io_t *io, double u)
{
    (void)ehss_paper_plant_advance(&io->ps, &io->pp, u);
}

/* ---- the loop ------------------------------------------------------------------------- */

static double seconds(const struct timespec *t)
{
    return (double)t->tv_sec + 1e-9 * (double)t->tv_nsec;
}

static void add_ns(struct timespec *t, long ns)
{
    t->tv_nsec += ns;
    while (t->tv_nsec >= 1000000000L) {
        t->tv_nsec -= 1000000000L;
        t->tv_sec += 1;
    }
}

int main(int argc, char **argv)
{
    ehss_c1_params_t p;
    ehss_c1_state_t s;
    io_t io;
    struct timespec next, a, b;
    long period_ns;
    int64_t k, n = argc > 1 ? atoll(argv[1]) : 0, overruns = 0, faults = 0;
    double step_max = 0.0, step_sum = 0.0, e1_max = 0.0;

    ehss_c1_default_params(&p);  /* the scenario's gains and limits; tune here */
    ehss_c1_init(&s, &p);
    if (io_open(&io) != 0) {
        fprintf(stderr, "rig_loop: cannot open the I/O\n");
        return 1;
    }
    period_ns = (long)(p.Ts * 1e9 + 0.5);
    clock_gettime(CLOCK_MONOTONIC, &next);
    for (k = 0; n == 0 || k < n; k++) {
        double meas[4], u, ref[4], dt, e1;
        int st;
        io_read(&io, meas);
        clock_gettime(CLOCK_MONOTONIC, &a);
        st = ehss_c1_step(&s, &p, (double)k * p.Ts, meas[0], meas[1], meas[2], meas[3], &u);
        clock_gettime(CLOCK_MONOTONIC, &b);
        io_write(&io, u);
        if (st == EHSS_C1_FAULT && faults++ == 0) {
            fprintf(stderr, "rig_loop: fault at t = %g s: %s (u = %g V until reset)\n",
                    (double)k * p.Ts, ehss_c1_fault_name(s.fault), u);
        }
        dt = seconds(&b) - seconds(&a);
        step_sum += dt;
        if (dt > step_max) {
            step_max = dt;
        }
        ehss_c1_reference((double)k * p.Ts, ref);
        e1 = meas[0] - ref[0];
        if (k * p.Ts >= 1.0 && (e1 > e1_max || -e1 > e1_max)) {
            e1_max = e1 > 0 ? e1 : -e1;
        }
        add_ns(&next, period_ns);
        clock_gettime(CLOCK_MONOTONIC, &a);
        if (seconds(&a) > seconds(&next)) {
            overruns++;  /* the period was missed: keep the schedule, count it */
        } else {
            clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL);
        }
    }
    printf("samples %lld, period %.1f us, step mean %.0f ns max %.0f ns, overruns %lld, "
           "faulted samples %lld, max |e1| after 1 s %.3g m\n", (long long)k, 1e6 * p.Ts,
           1e9 * step_sum / (double)(k > 0 ? k : 1), 1e9 * step_max, (long long)overruns,
           (long long)faults, e1_max);
    return 0;
}
