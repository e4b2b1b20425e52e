# Builds the standalone simulator of an exported crashdae model with cc against
# the system SUNDIALS (IDAS, KLU linear solver, sparse matrix, serial vector) and
# SuiteSparse KLU; on Debian: apt-get install libsundials-dev.
#   make [-j2]                   -> ./simulate
#   make libcrashdae_model.so    -> the model and driver as a shared library
CFLAGS       ?= -O2 -Wall
DRIVER_CFLAGS ?= -O3 -Wall
# the generated model is long straight-line code, cut into parts (model_part*.c) that
# compile side by side, at -O1 here: it runs anywhere.  Where the processor has AVX2,
# `make MODEL_CFLAGS="-O2 -mavx2 -ffp-contract=off"` (what crashdae's native library
# is built with there) takes 1.5x the compile for 7% fewer instructions a run and the
# same values bit for bit (no fused multiply-add), and builds model_lanes*.c: the
# recorded outputs four output points at once (14% fewer again; empty without AVX2).  The
# parts of the functions a run calls seldom (model_cold*.c: the iteration matrix and
# initial values) take -Og, which compiles in 0.6x the time of -O1 for a 1.4x slower
# call (crashdae's native library takes -O1: its sensitivity runs call the matrix at
# every step); the derived parameters run once per run and need no optimisation: tcc, where
# it is installed, compiles them in 0.03 s against gcc -O0's 2.2 s, to the same values
# bit for bit (no -Wall on generated code: its warnings say nothing to a reader, and it
# doubles the time of -O0).  crashdae's first use of a structure builds every part by
# tcc (MODEL_CC, COLD_CC, DERIVED_CC) while this optimised build runs in the background
MODEL_CFLAGS   ?= -O1
MODEL_CC       ?= $(CC)
COLD_CFLAGS    ?= -Og
DERIVED_CFLAGS ?= -O0
COLD_CC        ?= $(CC)
DERIVED_CC     ?= $(shell command -v tcc 2>/dev/null || echo $(CC))
# tcc's objects carry no note on the stack: the linker is told it is not executable
LDFLAGS        += -Wl,-z,noexecstack
PARTS        = model_part0.o model_part1.o model_part2.o model_part3.o model_lanes0.o \
               model_lanes1.o
COLD         = model_cold0.o model_cold1.o
SUITESPARSE  ?= /usr/include/suitesparse
CPPFLAGS     += -I$(SUITESPARSE)
LDLIBS       = -lsundials_idas -lsundials_sunlinsolklu -lsundials_sunmatrixsparse \
               -lsundials_nvecserial -lklu -lm

.PHONY: all clean
all: simulate

# longest first, so that make -j keeps every core busy to the end
simulate: model_derived.o $(COLD) $(PARTS) driver.o model.o main.o summary.o model_info.o \
          model_run.o model_checks.o model_margins.o
	$(CC) $(LDFLAGS) -o $@ $^ $(LDLIBS)

libcrashdae_model.so: model_derived.o $(COLD) $(PARTS) driver.o model.o model_info.o
	$(CC) -shared $(LDFLAGS) -o $@ $^ $(LDLIBS)

model.o $(PARTS): %.o: %.c
	$(MODEL_CC) $(CPPFLAGS) $(MODEL_CFLAGS) -fPIC -c -o $@ $<

$(COLD): %.o: %.c
	$(COLD_CC) $(CPPFLAGS) $(COLD_CFLAGS) -fPIC -c -o $@ $<

model_derived.o: model_derived.c
	$(DERIVED_CC) $(CPPFLAGS) $(DERIVED_CFLAGS) -fPIC -c -o $@ $<

# the driver's vector kernels (driver.c, fast_vector_ops) are loops of unknown length
# that only -O3's cost model vectorises (SSE2 on x86-64: the same operations per element,
# so the same values bit for bit), built a second time for AVX2 where the compiler can
# (driver.c WIDE_LOOPS; DRIVER_CFLAGS="-O3 -Wall -DWIDE_LOOPS=" builds SSE2 alone);
# compiled once per cache, its time does not count
driver.o: driver.c crashdae_model.h driver.h
	$(CC) $(CPPFLAGS) $(DRIVER_CFLAGS) -fPIC -c -o $@ $<

%.o: %.c crashdae_model.h driver.h summary.h
	$(CC) $(CPPFLAGS) $(CFLAGS) -fPIC -c -o $@ $<

clean:
	rm -f *.o simulate libcrashdae_model.so
