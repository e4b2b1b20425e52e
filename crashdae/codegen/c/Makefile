# Builds the standalone simulator of an exported crashdae model with cc against
# the system SUNDIALS (IDAS, KLU linear solver, sparse matrix, serial vector) and
# SuiteSparse KLU; on Debian: apt-get install libsundials-dev.
#   make [-j2]                   -> ./simulate
#   make libcrashdae_model.so    -> the model and driver as a shared library
CFLAGS       ?= -O2 -Wall
# the generated model is long straight-line code: -O1 compiles in half the time of
# -O2 and runs as fast
MODEL_CFLAGS ?= -O1 -Wall
SUITESPARSE  ?= /usr/include/suitesparse
CPPFLAGS     += -I$(SUITESPARSE)
LDLIBS       = -lsundials_idas -lsundials_sunlinsolklu -lsundials_sunmatrixsparse \
               -lsundials_nvecserial -lklu -lm

.PHONY: all clean
all: simulate

simulate: main.o driver.o model.o model_derived.o model_info.o model_run.o model_checks.o \
          model_margins.o
	$(CC) $(LDFLAGS) -o $@ $^ $(LDLIBS)

libcrashdae_model.so: driver.o model.o model_derived.o model_info.o
	$(CC) -shared $(LDFLAGS) -o $@ $^ $(LDLIBS)

model.o model_derived.o: %.o: %.c
	$(CC) $(CPPFLAGS) $(MODEL_CFLAGS) -fPIC -c -o $@ $<

%.o: %.c crashdae_model.h driver.h
	$(CC) $(CPPFLAGS) $(CFLAGS) -fPIC -c -o $@ $<

clean:
	rm -f *.o simulate libcrashdae_model.so
