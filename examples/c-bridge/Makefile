# The example bridges on libomm_bridge. Build the library first:
#   cargo build --release      (or: -p omm-bridge-capi)
#   make -C examples/c-bridge
#
# omm-c-bridge   (bridge.c, the runtime API) links the shared library
#                libomm_bridge.so with an rpath to LIBDIR;
# omm-cpp-bridge (cpp_bridge.cpp, the port API through omm_bridge.hpp)
#                links the static library libomm_bridge.a.
# An installed library: make LIBDIR=/usr/local/lib INCDIR=/usr/local/include/omm
# (or use pkg-config, docs/c-api.md).

ROOT   := $(abspath $(dir $(lastword $(MAKEFILE_LIST)))/../..)
LIBDIR ?= $(ROOT)/target/release
INCDIR ?= $(ROOT)/plant/capi/include
ABIDIR ?= $(ROOT)/shared/include
HERE   := $(abspath $(dir $(lastword $(MAKEFILE_LIST))))

CFLAGS   ?= -O2 -g
CXXFLAGS ?= -O2 -g
WARN     := -Wall -Wextra -Werror
CPPFLAGS += -I$(INCDIR) -I$(ABIDIR) -I$(HERE)
# What a Rust static library needs from the system (rustc --print native-static-libs).
STATIC_LIBS := -lgcc_s -lutil -lrt -lpthread -lm -ldl -lc

all: $(HERE)/omm-c-bridge $(HERE)/omm-cpp-bridge

$(HERE)/omm-c-bridge: $(HERE)/bridge.c $(HERE)/model.c $(HERE)/model.h $(INCDIR)/omm_bridge.h $(LIBDIR)/libomm_bridge.so
	$(CC) -std=c11 $(WARN) $(CFLAGS) $(CPPFLAGS) $(HERE)/bridge.c $(HERE)/model.c -o $@ \
	  -L$(LIBDIR) -lomm_bridge -Wl,-rpath,$(LIBDIR) -lm

$(HERE)/model.o: $(HERE)/model.c $(HERE)/model.h
	$(CC) -std=c11 $(WARN) $(CFLAGS) $(CPPFLAGS) -c $< -o $@

$(HERE)/omm-cpp-bridge: $(HERE)/cpp_bridge.cpp $(HERE)/model.o $(INCDIR)/omm_bridge.hpp $(INCDIR)/omm_bridge.h $(LIBDIR)/libomm_bridge.a
	$(CXX) -std=c++17 $(WARN) $(CXXFLAGS) $(CPPFLAGS) $(HERE)/cpp_bridge.cpp $(HERE)/model.o -o $@ \
	  $(LIBDIR)/libomm_bridge.a $(STATIC_LIBS)

$(LIBDIR)/libomm_bridge.so $(LIBDIR)/libomm_bridge.a:
	@echo "$@ is missing: run 'cargo build --release' (or -p omm-bridge-capi) first" >&2
	@false

clean:
	rm -f $(HERE)/omm-c-bridge $(HERE)/omm-cpp-bridge $(HERE)/model.o

.PHONY: all clean
