# The host example board. Build the library first, from the repository root:
#   cargo build -p hilrig-board-sdk            (or --release, then make PROFILE=release)
# then run `make` here. The program lands in target/sdk-c/host/pd_board.
ROOT := ../../../..
PROFILE ?= debug
# cargo's own variable: where it put the library, if not under the repository's target/.
CARGO_TARGET_DIR ?= $(ROOT)/target
LIB := $(CARGO_TARGET_DIR)/$(PROFILE)/libhilrig.a
OUT ?= $(ROOT)/target/sdk-c/host
CC ?= cc
CFLAGS ?= -std=c11 -Wall -Wextra -Werror -O2
LDLIBS := -lm -lpthread -ldl

$(OUT)/pd_board: pd_board.c ../common/pd.c ../common/pd.h ../../include/hilrig.h $(LIB)
	mkdir -p $(OUT)
	$(CC) $(CFLAGS) -I../../include -I../common -o $@ pd_board.c ../common/pd.c $(LIB) $(LDLIBS)

clean:
	rm -f $(OUT)/pd_board

.PHONY: clean
