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

# Paths reach the shell quoted, and a value holding a character the shell would act on is
# refused before anything runs (a file named `x; touch pwned #` must not become a command,
# not even under `make -n`, whose $(shell ...) still run). Spaces are allowed: `esc` writes
# them as make's targets need them, `q` quotes a path that has one for the recipes.
empty :=
sp    := $(empty) $(empty)
hash  := \#
lp    := (
rp    := )
esc    = $(subst $(sp),\$(sp),$(1))
q      = $(if $(findstring $(sp),$(1)),'$(1)',$(1))
SHELL_CHARS := ; & | < > ` ' " \ * ? [ ] { } ! $$ $(lp) $(rp) $(hash)
unsafe = $(strip $(foreach c,$(SHELL_CHARS),$(if $(findstring $(c),$(1)),$(c))))
$(foreach v,RIG OUT LOG RIP DT DELAY EXCITE VALIDATE_EXCITE Q R MC VERIFY_OPTS IDENTIFY_OPTS,\
  $(if $(call unsafe,$(value $(v))),$(error $(v)=$(value $(v)) holds $(call unsafe,$(value $(v))), which the shell would act on; give a name without it)))

OUT     ?= out/$(subst |,$(sp),$(basename $(notdir $(subst $(sp),|,$(RIG)))))
# Controller sample time [s] and input delay [samples]: the rig's, unless given.
ifeq ($(filter clean,$(MAKECMDGOALS)),)
ifeq ($(origin DT),undefined)
DT      := $(shell $(RIP) show $(call q,$(RIG)) --get sensors.sample_time)
endif
# Not read again when the sample time could not be: rip's message is printed once.
ifeq ($(origin DELAY),undefined)
ifneq ($(strip $(DT)),)
DELAY   := $(shell $(RIP) show $(call q,$(RIG)) --get actuator.delay)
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

IDENTIFY_ARGS = --delay $(DELAY) $(IDENTIFY_OPTS) --refine --compare $(call q,$(RIG))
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
$(shell mkdir -p $(call q,$(OUT)))
$(foreach step,IDENTIFY LINEARIZE DESIGN VERIFY,\
  $(if $(call same,$(file < $(OUT)/$(step).args),$($(step)_ARGS)),,\
    $(file > $(OUT)/$(step).args,$(strip $($(step)_ARGS)))))
endif

# Targets and prerequisites with their spaces escaped (make splits words at them).
O  = $(call esc,$(OUT))
RP = $(call esc,$(RIG))

demo: $(O)/report.html

$(O)/log.csv: $(RP)
	$(RIP) simulate $(call q,$(RIG)) -o $(call q,$@) $(EXCITE) --seed 1

$(O)/validate.csv: $(RP)
	$(RIP) simulate $(call q,$(RIG)) -o $(call q,$@) $(VALIDATE_EXCITE) --seed 2

# A simulated log is validated on a second simulated one; a real log has no such twin.
VALIDATE = $(if $(call same,$(OUT)/log.csv,$(LOG)),$(OUT)/validate.csv)

$(O)/rho.npz: $(call esc,$(LOG)) $(call esc,$(VALIDATE)) $(RP) $(O)/IDENTIFY.args
	$(RIP) identify $(call q,$(LOG)) -o $(call q,$@) $(IDENTIFY_ARGS) $(if $(VALIDATE),--validate $(call q,$(VALIDATE)))

$(O)/linear.npz: $(O)/rho.npz $(O)/LINEARIZE.args
	$(RIP) linearize $(call q,$<) -o $(call q,$@) $(LINEARIZE_ARGS)

$(O)/gains.npz: $(O)/linear.npz $(O)/DESIGN.args
	$(RIP) design $(call q,$<) -o $(call q,$@) $(DESIGN_ARGS)

$(O)/verify.json: $(O)/gains.npz $(O)/rho.npz $(RP) $(O)/VERIFY.args
	$(RIP) verify $(call q,$<) --rig $(call q,$(RIG)) --model $(call q,$(OUT)/rho.npz) $(VERIFY_ARGS) --report $(call q,$@) --plot $(call q,$(OUT)/verify.png)

$(O)/report.html: $(O)/verify.json $(call esc,$(LOG))
	$(RIP) report --gains $(call q,$(OUT)/gains.npz) --rig $(call q,$(RIG)) --model $(call q,$(OUT)/rho.npz) --verify $(call q,$(OUT)/verify.json) -o $(call q,$@)

clean:
	rm -rf -- $(call q,$(OUT))
