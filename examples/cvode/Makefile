# Build the CVODE driver for one generated model: make MODEL=sdof (or two_masses_gap, won2008_L_C1, ...)
MODEL ?= sdof
GEN = ../../generated/$(MODEL)
CFLAGS ?= -O2
cvode_$(MODEL): cvode_driver.c $(GEN)/$(MODEL).c
	$(CC) $(CFLAGS) -DMODEL_HEADER='"$(MODEL).h"' -DMODEL=$(MODEL) -I $(GEN) -o $@ cvode_driver.c $(GEN)/$(MODEL).c \
	  -lsundials_cvode -lsundials_nvecserial -lsundials_sunmatrixdense -lsundials_sunlinsoldense -lm
