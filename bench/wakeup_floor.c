/* Wake-up floor of this machine: sleep to each grid time t0 + k * period (absolute,
 * CLOCK_MONOTONIC) and print the wake-up times in ns, one per line, on stdout.
 * Built and run by bench/stream.py (a row of its table) when a C compiler is found:
 *   cc -O2 -o wakeup_floor wakeup_floor.c && ./wakeup_floor RATE_HZ SECONDS [fifo]
 * With "fifo" it asks for SCHED_FIFO priority 50 (root or CAP_SYS_NICE) and says on
 * stderr when it is refused. No ROS, no Python: what any program gets from the scheduler.
 */
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

int main(int argc, char **argv)
{
  if (argc < 3) {
    fprintf(stderr, "usage: %s RATE_HZ SECONDS [fifo]\n", argv[0]);
    return 2;
  }
  double rate = atof(argv[1]), seconds = atof(argv[2]);
  if (rate <= 0.0 || seconds <= 0.0) {
    fprintf(stderr, "RATE_HZ and SECONDS must be positive\n");
    return 2;
  }
  if (argc > 3 && strcmp(argv[3], "fifo") == 0) {
    struct sched_param param = {.sched_priority = 50};
    if (sched_setscheduler(0, SCHED_FIFO, &param) != 0) {
      perror("SCHED_FIFO refused, running at normal priority");
    }
  }
  long period = (long)(1e9 / rate + 0.5);
  long n = (long)(seconds * rate);
  long *wake = malloc(sizeof(long) * (size_t)n);
  if (wake == NULL) {
    return 1;
  }
  struct timespec t0, now;
  clock_gettime(CLOCK_MONOTONIC, &t0);
  long base = t0.tv_sec * 1000000000L + t0.tv_nsec, k = 0;
  for (long i = 0; i < n; i++) {
    long deadline = base + (++k) * period;
    struct timespec ts = {deadline / 1000000000L, deadline % 1000000000L};
    clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL);
    clock_gettime(CLOCK_MONOTONIC, &now);
    wake[i] = now.tv_sec * 1000000000L + now.tv_nsec;
    /* Woken late: the next deadline is the next grid time still ahead (skipped ones are
     * missed periods, counted by the reader from the gaps). */
    long passed = (wake[i] - base) / period;
    if (passed > k) {
      k = passed;
    }
  }
  for (long i = 0; i < n; i++) {
    printf("%ld\n", wake[i]);
  }
  free(wake);
  return 0;
}
