/*
 * How long one process's notification takes to reach another at a 1 kHz cycle, with the
 * receiver idle since the last cycle or woken on its own timer first (docs/benchmarks.md,
 * "Waking for the cycle"). No hil, no iceoryx2: two processes and two datagram sockets.
 *
 * The sender sleeps until t_k (absolute CLOCK_MONOTONIC timer), sends, and waits for the
 * reply; the receiver stamps the arrival and replies. With LEAD_US >= 0 the receiver
 * first sleeps (ppoll on its socket) until t_k - LEAD_US, then waits for the message.
 *
 *   gcc -O2 -o wake_hop docs/experiments/wake_hop.c
 *   ./wake_hop SENDER_CPU RECEIVER_CPU [LEAD_US]      e.g. ./wake_hop 0 1 0
 *
 * Prints the p50 of the sender's timer lateness, of the hop there and of the hop back, µs.
 */
#define _GNU_SOURCE
#include <poll.h>
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

enum { N = 3000 };
static const long PERIOD = 1000000;

static unsigned long long ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1000000000ull + t.tv_nsec;
}

static void pin(int cpu) {
    cpu_set_t s;
    CPU_ZERO(&s);
    CPU_SET(cpu, &s);
    sched_setaffinity(0, sizeof s, &s);
}

static int cmp(const void *a, const void *b) {
    unsigned long long x = *(const unsigned long long *)a, y = *(const unsigned long long *)b;
    return x < y ? -1 : x > y;
}

static double p50(unsigned long long *v) {
    qsort(v, N, sizeof *v, cmp);
    return v[N / 2] / 1e3;
}

int main(int argc, char **argv) {
    if (argc < 3) {
        fprintf(stderr, "usage: %s SENDER_CPU RECEIVER_CPU [LEAD_US]\n", argv[0]);
        return 2;
    }
    int to[2], back[2];
    long lead = argc > 3 ? atol(argv[3]) : -1;
    socketpair(AF_UNIX, SOCK_DGRAM, 0, to);
    socketpair(AF_UNIX, SOCK_DGRAM, 0, back);
    prctl(PR_SET_TIMERSLACK, 1000); /* 1 µs, as hil's processes */
    if (fork() == 0) {
        /* The receiver: m = {sent at, arrived at, t_k}. */
        pin(atoi(argv[2]));
        unsigned long long m[3], next = 0;
        for (int i = 0; i < N; i++) {
            if (lead >= 0 && next) {
                unsigned long long now = ns(), u = next - lead * 1000;
                if (u > now) {
                    struct timespec ts = {(u - now) / 1000000000ull, (u - now) % 1000000000ull};
                    struct pollfd p = {to[1], POLLIN, 0};
                    ppoll(&p, 1, &ts, 0);
                }
            }
            recv(to[1], m, sizeof m, 0);
            m[1] = ns();
            next = m[2] + PERIOD;
            send(back[1], m, sizeof m, 0);
        }
        return 0;
    }
    pin(atoi(argv[1]));
    static unsigned long long late[N], there[N], again[N];
    unsigned long long t0 = ns() + 10000000;
    for (int i = 0; i < N; i++) {
        unsigned long long t = t0 + i * PERIOD;
        struct timespec ts = {t / 1000000000ull, t % 1000000000ull};
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, 0);
        unsigned long long w = ns(), m[3] = {w, 0, t};
        send(to[0], m, sizeof m, 0);
        recv(back[0], m, sizeof m, 0);
        late[i] = w - t;
        there[i] = m[1] - w;
        again[i] = ns() - m[1];
    }
    wait(0);
    printf("lead %ld, CPUs %s %s: timer late p50 %.1f, hop there %.1f, hop back %.1f us\n", lead,
           argv[1], argv[2], p50(late), p50(there), p50(again));
    return 0;
}
