# ccgx: the exported controller (`ccgmpc export`).  `make` builds libccgx.a and example;
# `make bench` the timing tool; CC and CFLAGS may be overridden, e.g.
#   make CC=clang CFLAGS="-std=c99 -O2 -fsanitize=address,undefined"
# The default flags are the Python extension's optimisation (-O3, and the contraction of
# a * b + c into fused multiply-adds that GCC does outside ISO mode), so that the solver's
# iterates are those of the Python runtime.
CC ?= cc
CFLAGS ?= -std=c99 -O3 -ffp-contract=fast -Wall -Wextra -Werror -pedantic
OBJECTS = ccgx.o ccgx_ipm.o ccgx_polish.o

all: libccgx.a example

libccgx.a: $(OBJECTS)
	ar rcs $@ $(OBJECTS)

ccgx.o: ccgx.c ccgx.h ccgx_data.h ccgx_solvers.h
	$(CC) $(CFLAGS) -c ccgx.c -o $@

ccgx_ipm.o: ccgx_ipm.c ipm.c ccg_common.h ccgx_solvers.h
	$(CC) $(CFLAGS) -c ccgx_ipm.c -o $@

ccgx_polish.o: ccgx_polish.c polish.c ccg_common.h ccgx_solvers.h
	$(CC) $(CFLAGS) -c ccgx_polish.c -o $@

example: example.c ccgx.h ccgx_state_line.h libccgx.a
	$(CC) $(CFLAGS) example.c libccgx.a -lm -o $@

bench: bench.c ccgx.h ccgx_state_line.h libccgx.a
	$(CC) $(CFLAGS) bench.c libccgx.a -lm -o $@

clean:
	rm -f $(OBJECTS) libccgx.a example bench

.PHONY: all clean
