# The lab workflow, end to end, with real file dependencies: `make demo` runs
# simulate -> identify -> linearize -> design -> verify -> report on a rig, and a second
# `make` reruns only what changed (edit the rig file, the weights, the identify options...)
# or says the demo is up to date.
#
#   make demo                         the whole chain on configs/qube_servo2.yaml, in out/qube_servo2/
#   make demo RIG=configs/srv02_rotpen.yaml
#                                     the same on the SRV02, in out/srv02_rotpen/ (its own DT and DELAY)
#   make demo RIG=my_rig.yaml LOG=bench_log.csv IDENTIFY_OPTS="--counts 2048 --beta-offset pi"
#                                     identify from a real log (with its logger's options)
#   make clean                        remove $(OUT)
#
# OUT defaults to out/<rig file name>, so each rig keeps its own results. DT and DELAY
# default to the rig file's sensors.sample_time and actuator.delay (read by rip itself);
# DELAY reaches identify (--delay) as well as linearize. Options given in IDENTIFY_OPTS
# come after it and win.

RIG     ?= configs/qube_servo2.yaml
RIP     ?= rip
OUT     ?= out/$(basename $(notdir $(RIG)))
# Controller sample time [s] and input delay [samples]: the rig's, unless given.
ifeq ($(filter clean,$(MAKECMDGOALS)),)
ifeq ($(origin DT),undefined)
DT      := $(shell $(RIP) show $(RIG) --get sensors.sample_time)
endif
# Not read again when the sample time could not be: rip's message is printed once.
ifeq ($(origin DELAY),undefined)
ifneq ($(strip $(DT)),)
DELAY   := $(shell $(RIP) show $(RIG) --get actuator.delay)
endif
endif
endif
# Identification experiment: 20 s of rip simulate's default multisine (5 V, 0.5-3 Hz)
# from the hanging rest swings the pendulum ±1.4 rad or more without saturating.
EXCITE  ?= --duration 20
VALIDATE_EXCITE ?= --duration 10
Q       ?= 5,50,0.1,0.5
R       ?= 1
MC      ?= 200
VERIFY_OPTS ?=
LOG     ?= $(OUT)/log.csv
# How identify reads LOG (column names, counts, offsets...; see rip identify --help).
IDENTIFY_OPTS ?=


.PHONY: demo clean
.DELETE_ON_ERROR:

IDENTIFY_ARGS = --delay $(DELAY) $(IDENTIFY_OPTS) --refine --compare $(RIG)
LINEARIZE_ARGS = --dt $(DT) --delay $(DELAY)
DESIGN_ARGS = --discrete --q $(Q) --r $(R)
VERIFY_ARGS = --monte-carlo $(MC) $(VERIFY_OPTS)

# Each step's options as a file that changes only when they do (written while make
# reads this file, so a second `make` finds nothing to do): `make Q=...` reruns design,
# verify and report, and nothing else.
same = $(and $(findstring x$(strip $(1))x,x$(strip $(2))x),$(findstring x$(strip $(2))x,x$(strip $(1))x))
ifeq ($(filter clean,$(MAKECMDGOALS)),)
ifeq ($(strip $(DT)),)
$(error could not read sensors.sample_time from $(RIG) (see the message above); give DT=...)
endif
ifeq ($(strip $(DELAY)),)
$(error could not read actuator.delay from $(RIG) (see the message above); give DELAY=...)
endif
$(shell mkdir -p $(OUT))
$(foreach step,IDENTIFY LINEARIZE DESIGN VERIFY,\
  $(if $(call same,$(file < $(OUT)/$(step).args),$($(step)_ARGS)),,\
    $(file > $(OUT)/$(step).args,$(strip $($(step)_ARGS)))))
endif

demo: $(OUT)/report.html

$(OUT)/log.csv: $(RIG)
	$(RIP) simulate $(RIG) -o $@ $(EXCITE) --seed 1

$(OUT)/validate.csv: $(RIG)
	$(RIP) simulate $(RIG) -o $@ $(VALIDATE_EXCITE) --seed 2

# A simulated log is validated on a second simulated one; a real log has no such twin.
VALIDATE = $(if $(filter $(OUT)/log.csv,$(LOG)),$(OUT)/validate.csv)

$(OUT)/rho.npz: $(LOG) $(VALIDATE) $(RIG) $(OUT)/IDENTIFY.args
	$(RIP) identify $(LOG) -o $@ $(IDENTIFY_ARGS) $(addprefix --validate ,$(VALIDATE))

$(OUT)/linear.npz: $(OUT)/rho.npz $(OUT)/LINEARIZE.args
	$(RIP) linearize $< -o $@ $(LINEARIZE_ARGS)

$(OUT)/gains.npz: $(OUT)/linear.npz $(OUT)/DESIGN.args
	$(RIP) design $< -o $@ $(DESIGN_ARGS)

$(OUT)/verify.json: $(OUT)/gains.npz $(OUT)/rho.npz $(RIG) $(OUT)/VERIFY.args
	$(RIP) verify $< --rig $(RIG) --model $(OUT)/rho.npz $(VERIFY_ARGS) --report $@ --plot $(OUT)/verify.png

$(OUT)/report.html: $(OUT)/verify.json $(LOG)
	$(RIP) report --gains $(OUT)/gains.npz --rig $(RIG) --model $(OUT)/rho.npz --verify $(OUT)/verify.json -o $@

clean:
	rm -rf $(OUT)
