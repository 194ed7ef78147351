# The lab workflow, end to end, with real file dependencies: `make demo` runs
# simulate -> identify -> linearize -> design -> verify -> report on the default rig, and
# a second `make` reruns only what changed (edit the rig file, the weights, ...).
#
#   make demo                         the whole chain on configs/qube_servo2.yaml
#   make demo RIG=configs/srv02_rotpen.yaml OUT=out/srv02 DT=0.002 DELAY=1
#   make demo LOG=my_log.csv IDENTIFY_OPTS="--counts 2048 --beta-offset pi"
#                                     identify from a real log (with its logger's options)
#   make clean

RIG     ?= configs/qube_servo2.yaml
OUT     ?= out
RIP     ?= rip
# Controller sample time [s] and input delay [samples] of the rig (its sensors.sample_time
# and actuator.delay).
DT      ?= 0.002
DELAY   ?= 0
# Identification experiment: 20 s of rip simulate's default multisine (5 V, 0.5-3 Hz)
# from the hanging rest swings the pendulum ±1.4 rad or more without saturating.
EXCITE  ?= --duration 20
Q       ?= 5,50,0.1,0.5
R       ?= 1
MC      ?= 200
LOG     ?= $(OUT)/log.csv
# How identify reads LOG (column names, counts, offsets, delay...; see rip identify --help).
IDENTIFY_OPTS ?=

.PHONY: demo clean FORCE
.DELETE_ON_ERROR:

# The design weights as a file that changes only when they do, so `make Q=...` reruns
# design, verify and report, and nothing else.
DESIGN_ARGS = --discrete --q $(Q) --r $(R)

demo: $(OUT)/report.html

$(OUT):
	mkdir -p $@

$(OUT)/log.csv: $(RIG) | $(OUT)
	$(RIP) simulate $(RIG) -o $@ $(EXCITE) --seed 1

$(OUT)/validate.csv: $(RIG) | $(OUT)
	$(RIP) simulate $(RIG) -o $@ --duration 10 --seed 2

# A simulated log is validated on a second simulated one; a real log has no such twin.
VALIDATE = $(if $(filter $(OUT)/log.csv,$(LOG)),$(OUT)/validate.csv)

$(OUT)/rho.npz: $(LOG) $(VALIDATE)
	$(RIP) identify $(LOG) $(IDENTIFY_OPTS) -o $@ --refine --compare $(RIG) $(addprefix --validate ,$(VALIDATE))

$(OUT)/linear.npz: $(OUT)/rho.npz
	$(RIP) linearize $< -o $@ --dt $(DT) --delay $(DELAY)

$(OUT)/design.args: FORCE | $(OUT)
	@echo '$(DESIGN_ARGS)' | cmp -s - $@ || echo '$(DESIGN_ARGS)' > $@

$(OUT)/gains.npz: $(OUT)/linear.npz $(OUT)/design.args
	$(RIP) design $< -o $@ $(DESIGN_ARGS)

$(OUT)/verify.json: $(OUT)/gains.npz $(OUT)/rho.npz $(RIG)
	$(RIP) verify $< --rig $(RIG) --model $(OUT)/rho.npz --monte-carlo $(MC) --report $@ --plot $(OUT)/verify.png

$(OUT)/report.html: $(OUT)/verify.json $(LOG)
	$(RIP) report --gains $(OUT)/gains.npz --rig $(RIG) --model $(OUT)/rho.npz --log $(LOG) -o $@

clean:
	rm -rf $(OUT)
