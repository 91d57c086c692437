# Build the CVODE driver for one generated model:
#   make MODEL=won2008_N_L                      (a folder of generated/)
#   make MODEL=abutment_hfd GEN=/path/to/folder (a folder written by bridgegen generate -o)
#   make MODEL=sdof OUT=/tmp/cvode_sdof          (the executable elsewhere)
# Run: ./cvode_$(MODEL) record.txt $(GEN)/$(MODEL).json [--rtol R] [NAME=VALUE ...]
MODEL ?= sdof
GEN ?= ../../generated/$(MODEL)
CC ?= cc
OUT ?= cvode_$(MODEL)
CFLAGS ?= -O2 -std=c99 -Wall -Wextra
LDLIBS = -lsundials_cvode -lsundials_nvecserial -lsundials_sunmatrixdense -lsundials_sunlinsoldense -lm
$(OUT): cvode_driver.c $(GEN)/$(MODEL).c $(GEN)/$(MODEL).h
	$(CC) $(CFLAGS) -DMODEL_HEADER='"$(MODEL).h"' -DMODEL=$(MODEL) -I $(GEN) -o $@ cvode_driver.c $(GEN)/$(MODEL).c $(LDLIBS)
clean:
	rm -f cvode_*
.PHONY: clean
