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
#   make demo RIG=my_rig.yaml LOG=bench_log.csv VALIDATE_LOG="run_2.csv run_3.csv"
#                                     ... and score it on held-out logs (identify --validate)
#   make clean                        remove $(OUT)
#
# OUT defaults to out/<rig file name>, so each rig keeps its own results. DT and DELAY
# default to the rig file's sensors.sample_time and actuator.delay (read by rip itself);
# DELAY reaches identify (--delay) as well as linearize. Options given in IDENTIFY_OPTS
# come after it and win.

RIG     ?= configs/qube_servo2.yaml
RIP     ?= rip

# No value given to make can add a command. Every value reaches the shell quoted: a path
# as one word (`q`), an option list word by word (`qs`; make splits words at spaces, tabs
# and newlines, so no newline survives), each word in single quotes unless it is made only
# of characters the shell takes literally. Before that, a value holding a character the
# shell or make would act on (newline and tab included) is refused before anything runs:
# even `make -n` runs $(shell ...), and a `$` would be expanded by make itself. The helpers
# are `override`, so a command-line `q=` or `IDENTIFY_ARGS=` cannot replace them.
override empty :=
override sp    := $(empty) $(empty)
override tab   := $(empty)	$(empty)
override define nl


endef
override comma := ,
override hash  := \#
override lp    := (
override rp    := )
override SHELL := /bin/sh
override esc    = $(subst $(sp),\$(sp),$(1))
override SAFE  := a b c d e f g h i j k l m n o p q r s t u v w x y z A B C D E F G H I J K L M N O P Q R S T U V W X Y Z \
                  0 1 2 3 4 5 6 7 8 9 _ . / + - = : @ % $(comma)
override unsafe_rest = $(if $(2),$(call unsafe_rest,$(subst $(firstword $(2)),,$(1)),$(wordlist 2,$(words $(2)),$(2))),$(1))
override qw     = $(if $(call unsafe_rest,$(1),$(SAFE)),'$(subst ','\'',$(1))',$(1))
override q      = $(if $(findstring $(sp),$(1)),'$(subst ','\'',$(1))',$(call qw,$(1)))
override qs     = $(foreach w,$(1),$(call qw,$(w)))
override SHELL_CHARS := ; & | < > ` ' " \ * ? [ ] { } ! $$ $(lp) $(rp) $(hash)
override unsafe = $(strip $(foreach c,$(SHELL_CHARS),$(if $(findstring $(c),$(1)),$(c))) \
                    $(if $(findstring $(nl),$(1)),newline) $(if $(findstring $(tab),$(1)),tab))
override PASSED := RIG OUT LOG VALIDATE_LOG RIP DT DELAY EXCITE VALIDATE_EXCITE Q R MC VERIFY_OPTS IDENTIFY_OPTS
$(foreach v,$(PASSED),\
  $(if $(call unsafe,$(value $(v))),$(error $(v)=$(subst $(nl), ,$(value $(v))) holds $(call unsafe,$(value $(v))), which the shell would act on; give a name without it)))

OUT     ?= out/$(subst |,$(sp),$(basename $(notdir $(subst $(sp),|,$(RIG)))))
# Controller sample time [s] and input delay [samples]: the rig's, unless given.
ifeq ($(filter clean,$(MAKECMDGOALS)),)
ifeq ($(origin DT),undefined)
DT      := $(shell $(call qs,$(RIP)) show $(call q,$(RIG)) --get sensors.sample_time)
endif
# Not read again when the sample time could not be: rip's message is printed once.
ifeq ($(origin DELAY),undefined)
ifneq ($(strip $(DT)),)
DELAY   := $(shell $(call qs,$(RIP)) show $(call q,$(RIG)) --get actuator.delay)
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
# Held-out log(s) for identify --validate when LOG is a real one (a simulated LOG is
# validated on a second simulated log, $(OUT)/validate.csv). Paths without spaces.
VALIDATE_LOG ?=
# How identify reads LOG (column names, counts, offsets...; see rip identify --help).
IDENTIFY_OPTS ?=


.PHONY: demo clean
.DELETE_ON_ERROR:

override IDENTIFY_ARGS = --delay $(call qw,$(DELAY)) $(call qs,$(IDENTIFY_OPTS)) --refine --compare $(call q,$(RIG))
override LINEARIZE_ARGS = --dt $(call qw,$(DT)) --delay $(call qw,$(DELAY))
override DESIGN_ARGS = --discrete --q $(call qs,$(Q)) --r $(call qs,$(R))
override VERIFY_ARGS = --monte-carlo $(call qs,$(MC)) $(call qs,$(VERIFY_OPTS))
override RIPQ = $(call qs,$(RIP))

# Each step's options as a file that changes only when they do (written while make
# reads this file, so a second `make` finds nothing to do): `make Q=...` reruns design,
# verify and report, and nothing else.
override same = $(and $(findstring x$(strip $(1))x,x$(strip $(2))x),$(findstring x$(strip $(2))x,x$(strip $(1))x))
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
override O  = $(call esc,$(OUT))
override RP = $(call esc,$(RIG))

demo: $(O)/report.html

$(O)/log.csv: $(RP)
	$(RIPQ) simulate $(call q,$(RIG)) -o $(call q,$@) $(call qs,$(EXCITE)) --seed 1

$(O)/validate.csv: $(RP)
	$(RIPQ) simulate $(call q,$(RIG)) -o $(call q,$@) $(call qs,$(VALIDATE_EXCITE)) --seed 2

# A simulated log is validated on a second simulated one; a real log on VALIDATE_LOG, if given.
override SIMULATED = $(call same,$(OUT)/log.csv,$(LOG))
override VALIDATE = $(if $(SIMULATED),$(call esc,$(OUT)/validate.csv),$(strip $(VALIDATE_LOG)))
override VALIDATE_ARG = $(if $(SIMULATED),$(call q,$(OUT)/validate.csv),$(call qs,$(VALIDATE_LOG)))

$(O)/rho.npz: $(call esc,$(LOG)) $(VALIDATE) $(RP) $(O)/IDENTIFY.args
	$(RIPQ) identify $(call q,$(LOG)) -o $(call q,$@) $(IDENTIFY_ARGS) $(if $(VALIDATE),--validate $(VALIDATE_ARG))

$(O)/linear.npz: $(O)/rho.npz $(O)/LINEARIZE.args
	$(RIPQ) linearize $(call q,$<) -o $(call q,$@) $(LINEARIZE_ARGS)

$(O)/gains.npz: $(O)/linear.npz $(O)/DESIGN.args
	$(RIPQ) design $(call q,$<) -o $(call q,$@) $(DESIGN_ARGS)

$(O)/verify.json: $(O)/gains.npz $(O)/rho.npz $(RP) $(O)/VERIFY.args
	$(RIPQ) verify $(call q,$<) --rig $(call q,$(RIG)) --model $(call q,$(OUT)/rho.npz) $(VERIFY_ARGS) --report $(call q,$@) --plot $(call q,$(OUT)/verify.png)

$(O)/report.html: $(O)/verify.json $(call esc,$(LOG))
	$(RIPQ) report --gains $(call q,$(OUT)/gains.npz) --rig $(call q,$(RIG)) --model $(call q,$(OUT)/rho.npz) --verify $(call q,$(OUT)/verify.json) -o $(call q,$@)

clean:
	rm -rf -- $(call q,$(OUT))
