-- orbitrig capture core (fpga/SPEC.md, version 1.0): timestamps every accepted edge of
-- G_N_DIGITAL inputs with a 60-bit counter at the capture clock, samples G_N_ANALOG 16-bit inputs on
-- a period, and streams 64-bit words through a valid/ready output meant for a DMA FIFO write.
--
-- Conventions (SPEC sections 2 and 7): cycle t is the work done at rising edge t; every input
-- port is sampled at the edge, so a register value sampled at edge t applies to cycle t. Cycle 0
-- is the first edge that samples arm = 1 after arm = 0. Within a cycle: (1) the FIFO head is
-- transferred if out_ready = 1, (2) one word is written into the FIFO, decided on the state at
-- the start of the cycle, (3) the events of the cycle enter their pending registers or are
-- dropped. All ports are std_logic / std_logic_vector (IP Integration Node compatible).

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

use work.orbitrig_capture_pkg.all;

entity orbitrig_capture_core is
    generic (
        G_N_DIGITAL  : positive := 3;            -- edge channels, 1 .. 16
        G_N_ANALOG   : natural  := 2;            -- analog channels, 0 .. 4
        G_FIFO_DEPTH : positive := 1024;         -- output FIFO words, >= 2
        G_CLOCK_HZ   : positive := 80_000_000    -- capture clock, written into the header word
    );
    port (
        clk   : in std_logic;
        reset : in std_logic;  -- asynchronous, active high

        din     : in std_logic_vector(G_N_DIGITAL - 1 downto 0);            -- asynchronous pins
        ai_data : in std_logic_vector(ai_width(G_N_ANALOG) - 1 downto 0);   -- ch m at 16m+15:16m

        out_data  : out std_logic_vector(63 downto 0);
        out_valid : out std_logic;
        out_ready : in  std_logic;

        -- controls (SPEC section 8)
        arm                    : in std_logic;
        channel_enable         : in std_logic_vector(15 downto 0);
        edge_mode              : in std_logic_vector(31 downto 0);
        glitch_filter_ticks    : in std_logic_vector(15 downto 0);
        analog_enable          : in std_logic_vector(15 downto 0);
        analog_period_ticks    : in std_logic_vector(31 downto 0);
        heartbeat_period_ticks : in std_logic_vector(31 downto 0);
        timestamp_preload      : in std_logic_vector(63 downto 0);
        clear_overflow         : in std_logic;

        -- indicators
        armed            : out std_logic;
        overflow_sticky  : out std_logic;
        dropped_events   : out std_logic_vector(31 downto 0);
        timestamp        : out std_logic_vector(63 downto 0);
        fifo_level       : out std_logic_vector(31 downto 0);
        firmware_id      : out std_logic_vector(31 downto 0);
        firmware_version : out std_logic_vector(31 downto 0);
        clock_hz         : out std_logic_vector(31 downto 0);
        num_digital      : out std_logic_vector(7 downto 0);
        num_analog       : out std_logic_vector(7 downto 0);
        fifo_depth       : out std_logic_vector(31 downto 0)
    );
end entity;

architecture rtl of orbitrig_capture_core is

    -- sources in fixed priority order: header, heartbeat, edge channels, analog channels
    constant SRC_HEADER    : natural := 0;
    constant SRC_HEARTBEAT : natural := 1;
    constant SRC_EDGE0     : natural := 2;
    constant SRC_ANALOG0   : natural := 2 + G_N_DIGITAL;
    constant N_SOURCES     : natural := 2 + G_N_DIGITAL + G_N_ANALOG;

    constant LEVEL_BITS : positive := bits_for(G_FIFO_DEPTH);
    constant AGE_MAX    : unsigned(31 downto 0) := (others => '1');
    constant DROPS_MAX  : unsigned(COUNT_BITS - 1 downto 0) := (others => '1');
    constant TOTAL_MAX  : unsigned(31 downto 0) := (others => '1');

    -- reset: asserted asynchronously, released on a clock edge
    signal reset_pipe : std_logic_vector(1 downto 0) := "11";
    signal core_reset : std_logic;

    -- timebase
    signal arm_q      : std_logic := '0';
    signal start      : std_logic;   -- this cycle is cycle 0
    signal t_reg      : unsigned(TIMESTAMP_BITS - 1 downto 0) := (others => '0');
    signal t_now      : unsigned(TIMESTAMP_BITS - 1 downto 0);  -- T(t)
    signal t_prev40   : std_logic_vector(EVENT_TS_BITS - 1 downto 0) := (others => '0');  -- T(t-1)
    signal t_prev2_40 : std_logic_vector(EVENT_TS_BITS - 1 downto 0) := (others => '0');  -- T(t-2)

    -- periodic sources: hb_cnt and an_cnt hold min(age + 1, 2^32 - 1), the age the cycle
    -- compares with its period, so the comparison reads a register, not an incrementer
    signal hb_cnt     : unsigned(31 downto 0) := to_unsigned(1, 32);
    signal an_cnt     : unsigned(31 downto 0) := (others => '1');
    signal hb_fire    : std_logic;
    signal an_fire    : std_logic;

    -- the events of this cycle, per source
    type t40_array_t is array (natural range <>) of std_logic_vector(EVENT_TS_BITS - 1 downto 0);
    signal ev_t40_q   : t40_array_t(0 to G_N_DIGITAL - 1);   -- per channel, a cycle late
    signal ev_valid   : std_logic_vector(N_SOURCES - 1 downto 0);
    signal ev_word    : word_array_t(0 to N_SOURCES - 1);

    -- pending registers and the overflow state
    signal pend_valid : std_logic_vector(N_SOURCES - 1 downto 0) := (others => '0');
    signal pend_word  : word_array_t(SRC_HEARTBEAT to N_SOURCES - 1);  -- the header is a constant
    signal pend_load  : std_logic_vector(N_SOURCES - 1 downto 0);   -- empty after the write
    signal pend_valid_next : std_logic_vector(N_SOURCES - 1 downto 0);
    signal due_next   : std_logic;
    signal sticky_next : std_logic;
    signal record_hb_due : std_logic := '0';   -- the overflow record's HEARTBEAT is next
    signal sticky     : std_logic := '0';

    -- Drop counting, one cycle behind: the events dropped in cycle t - 1 are a register
    -- (dropped_q) that cycle t adds to the counts. drops(t), the unreported count at the start
    -- of cycle t, is drops_acc + |dropped_q| (saturating); DroppedEvents after cycle t - 1 is
    -- total_acc + |dropped_q|; drops_nz is drops(t) /= 0, kept as its own register.
    signal dropped    : std_logic_vector(N_SOURCES - 1 downto 0);   -- dropped in this cycle
    signal dropped_q  : std_logic_vector(N_SOURCES - 1 downto 0) := (others => '0');
    -- |dropped| per 4-bit group, registered beside dropped_q (the groups sum in cycle t)
    constant N_DROP_GROUPS : positive := n_groups(N_SOURCES);
    signal group_cnt_q : group_counts_t(0 to N_DROP_GROUPS - 1) := (others => (others => '0'));
    signal drops_acc  : unsigned(COUNT_BITS - 1 downto 0) := (others => '0');
    signal total_acc  : unsigned(31 downto 0) := (others => '0');
    signal drops_nz   : std_logic := '0';
    signal drops      : unsigned(COUNT_BITS - 1 downto 0);   -- drops(t)
    signal total_dropped : unsigned(31 downto 0);              -- DroppedEvents now
    signal drops_acc_next : unsigned(COUNT_BITS - 1 downto 0);
    signal drops_nz_next : std_logic;
    -- first_drop likewise: the timestamp of the lowest-numbered event dropped in cycle t - 1
    -- when no drop was unreported then (first_fresh_q), else the register first_q. The
    -- timestamps of cycle t - 1's events are registers in cycle t (ev_t36_q).
    type t36_array_t is array (natural range <>) of std_logic_vector(35 downto 0);
    signal ev_t36_q   : t36_array_t(0 to N_SOURCES - 1);
    signal first_q    : std_logic_vector(35 downto 0) := (others => '0');
    signal first_fresh_q : std_logic := '0';
    signal first_fresh_next : std_logic;
    signal first_drop : std_logic_vector(35 downto 0);   -- first_drop(t)

    -- FIFO interface
    signal fifo_wr    : std_logic;
    signal fifo_wdata : word_t;
    signal fifo_pop   : std_logic;
    signal fifo_head  : word_t;
    signal fifo_occ   : unsigned(LEVEL_BITS - 1 downto 0);
    signal fifo_empty, fifo_full, fifo_almost_full : std_logic;
    signal head_valid : std_logic;

begin

    assert G_N_DIGITAL <= 16 report "G_N_DIGITAL must be 1..16" severity failure;
    assert G_N_ANALOG <= 4 report "G_N_ANALOG must be 0..4" severity failure;
    assert G_FIFO_DEPTH >= 2 report "G_FIFO_DEPTH must be at least 2" severity failure;

    ---------------------------------------------------------------------------------------------
    -- reset bridge: the VI's reset may be released at any time relative to clk
    ---------------------------------------------------------------------------------------------
    reset_bridge : process (clk, reset)
    begin
        if reset = '1' then
            reset_pipe <= "11";
        elsif rising_edge(clk) then
            reset_pipe <= reset_pipe(0) & '0';
        end if;
    end process;
    core_reset <= reset_pipe(1);

    ---------------------------------------------------------------------------------------------
    -- timebase: T(t) = (TimestampPreload + t) mod 2^60, free running, also while disarmed
    ---------------------------------------------------------------------------------------------
    start <= arm and not arm_q;
    t_now <= unsigned(timestamp_preload(TIMESTAMP_BITS - 1 downto 0)) when start = '1' else t_reg;

    timebase : process (clk, core_reset)
    begin
        if core_reset = '1' then
            arm_q <= '0';
            t_reg <= (others => '0');
            t_prev40 <= (others => '0');
            t_prev2_40 <= (others => '0');
        elsif rising_edge(clk) then
            arm_q <= arm;
            t_reg <= t_now + 1;
            t_prev40 <= std_logic_vector(t_now(EVENT_TS_BITS - 1 downto 0));
            t_prev2_40 <= t_prev40;
        end if;
    end process;

    ---------------------------------------------------------------------------------------------
    -- header (cycle 0), heartbeat (cycle 0, then every HeartbeatPeriodTicks), analog timer
    ---------------------------------------------------------------------------------------------
    -- The age since the last event, in the cycle's comparison, is hb_cnt / an_cnt (saturating);
    -- at arm the heartbeat fires unconditionally and the analog age counts as 2^32 - 1, which
    -- is at least every period.
    hb_fire <= '1' when start = '1' or (unsigned(heartbeat_period_ticks) /= 0
                                        and hb_cnt >= unsigned(heartbeat_period_ticks))
               else '0';
    an_fire <= '1' when G_N_ANALOG > 0 and unsigned(analog_period_ticks) /= 0
                        and (start = '1' or an_cnt >= unsigned(analog_period_ticks))
               else '0';

    timers : process (clk, core_reset)
    begin
        if core_reset = '1' then
            hb_cnt <= to_unsigned(1, 32);
            an_cnt <= AGE_MAX;
        elsif rising_edge(clk) then
            if arm = '1' then
                -- the age becomes 0 at an event: the next cycle compares 1
                if hb_fire = '1' then
                    hb_cnt <= to_unsigned(1, 32);
                elsif hb_cnt /= AGE_MAX then
                    hb_cnt <= hb_cnt + 1;
                end if;
                if an_fire = '1' then
                    an_cnt <= to_unsigned(1, 32);
                elsif start = '1' then
                    an_cnt <= AGE_MAX;
                elsif an_cnt /= AGE_MAX then
                    an_cnt <= an_cnt + 1;
                end if;
            end if;
        end if;
    end process;

    ev_valid(SRC_HEADER) <= start;
    ev_word(SRC_HEADER) <= header_word(G_N_DIGITAL, G_N_ANALOG, G_CLOCK_HZ);
    ev_valid(SRC_HEARTBEAT) <= arm and hb_fire;
    ev_word(SRC_HEARTBEAT) <= heartbeat_word(t_now);

    analog_sources : for m in 0 to G_N_ANALOG - 1 generate
        ev_valid(SRC_ANALOG0 + m) <= arm and an_fire and analog_enable(m);
        ev_word(SRC_ANALOG0 + m) <= analog_word(m, ai_data(16 * m + 15 downto 16 * m),
                                                std_logic_vector(t_now(EVENT_TS_BITS - 1 downto 0)));
        ev_t36_q(SRC_ANALOG0 + m) <= t_prev40(35 downto 0);
    end generate;
    -- the header and the heartbeat are never counted as drops
    ev_t36_q(SRC_HEADER) <= (others => '0');
    ev_t36_q(SRC_HEARTBEAT) <= (others => '0');

    ---------------------------------------------------------------------------------------------
    -- edge channels
    ---------------------------------------------------------------------------------------------
    edge_sources : for k in 0 to G_N_DIGITAL - 1 generate
        channel : entity work.orbitrig_edge_channel
            generic map (CHANNEL => k)
            port map (
                clk => clk, reset => core_reset, din => din(k), start => start, armed => arm,
                glitch_ticks => glitch_filter_ticks, enable => channel_enable(k),
                rise_enable => edge_mode(2 * k), fall_enable => edge_mode(2 * k + 1),
                t_prev2_40 => t_prev2_40,
                ev_valid => ev_valid(SRC_EDGE0 + k), ev_word => ev_word(SRC_EDGE0 + k),
                ev_t40_q => ev_t40_q(k));
        ev_t36_q(SRC_EDGE0 + k) <= ev_t40_q(k)(35 downto 0);
    end generate;

    ---------------------------------------------------------------------------------------------
    -- arbitration: one FIFO write per cycle, pending registers, overflow accounting
    ---------------------------------------------------------------------------------------------
    -- arming empties the FIFO in cycle 0, so nothing is presented in that cycle
    head_valid <= '1' when fifo_empty = '0' and start = '0' else '0';
    fifo_pop <= head_valid and out_ready;

    -- The counts at the start of the cycle: saturating sums, the carry out is the saturation.
    counts : process (all)
        variable n      : unsigned(COUNT_SUM_BITS - 1 downto 0);
        variable sum24  : unsigned(COUNT_BITS downto 0);
        variable sum32  : unsigned(32 downto 0);
    begin
        n := sum_counts(group_cnt_q);
        sum24 := resize(drops_acc, COUNT_BITS + 1) + n;
        if sum24(COUNT_BITS) = '1' then
            drops <= DROPS_MAX;
        else
            drops <= sum24(COUNT_BITS - 1 downto 0);
        end if;
        sum32 := resize(total_acc, 33) + n;
        if sum32(32) = '1' then
            total_dropped <= TOTAL_MAX;
        else
            total_dropped <= sum32(31 downto 0);
        end if;
        -- the lowest-numbered source wins: scanned downwards, the last match stays
        first_drop <= first_q;
        if first_fresh_q = '1' then
            for s in N_SOURCES - 1 downto SRC_EDGE0 loop
                if dropped_q(s) = '1' then
                    first_drop <= ev_t36_q(s);
                end if;
            end loop;
        end if;
    end process;

    -- What the cycle does, decided on the state at its start (arming empties everything first).
    arbiter_decide : process (all)
        variable room_1     : boolean;   -- occ < D
        variable room_2     : boolean;   -- occ <= D - 2
        variable pv         : std_logic_vector(N_SOURCES - 1 downto 0);
        variable unreported : boolean;   -- drops > 0 (after this cycle's write)
        variable recorded   : boolean;   -- this cycle writes the OVERFLOW word
        variable wr         : std_logic;
        variable wdata      : word_t;
        variable any_full   : boolean;   -- a pending register is full
        variable grant      : std_logic_vector(N_SOURCES - 1 downto 0);  -- the lowest full one
        variable granted_word : word_t;
        variable any_drop   : boolean;
        variable drop_v     : std_logic_vector(N_SOURCES - 1 downto 0);
    begin
        if start = '1' then
            room_1 := true;
            room_2 := true;
            pv := (others => '0');
            unreported := false;
        else
            room_1 := fifo_full = '0';
            room_2 := fifo_almost_full = '0';
            pv := pend_valid;
            unreported := drops_nz = '1';
        end if;
        due_next <= '0';
        recorded := false;

        -- the lowest-numbered full pending register, one-hot, and its word as an AND-OR of all
        -- the words (a balanced tree, not a chain of multiplexers); from registers only
        any_full := false;
        grant := (others => '0');
        granted_word := (others => '0');
        for s in 0 to N_SOURCES - 1 loop
            if pend_valid(s) = '1' and not any_full then
                grant(s) := '1';
            end if;
            any_full := any_full or pend_valid(s) = '1';
            if s = SRC_HEADER then
                -- a constant: no register holds it
                granted_word := granted_word or (ev_word(SRC_HEADER) and (word_t'range => grant(s)));
            else
                granted_word := granted_word or (pend_word(s) and (word_t'range => grant(s)));
            end if;
        end loop;

        -- 2. one write into the FIFO. The word is chosen from registers only; arming (which
        -- empties everything first) only decides that nothing is written in cycle 0.
        if record_hb_due = '1' then
            wdata := heartbeat_word(t_reg);              -- T(t) outside cycle 0
        elsif drops_nz = '1' then
            wdata := overflow_word(drops, first_drop);
        else
            wdata := granted_word;
        end if;
        wr := '0';
        if start = '0' and record_hb_due = '1' then
            wr := '1';                                   -- the overflow record's HEARTBEAT
        elsif unreported then
            if room_2 then                               -- the record needs two free slots
                wr := '1';
                unreported := false;
                recorded := true;
                due_next <= '1';
            end if;
        elsif room_1 and any_full and start = '0' then
            wr := '1';
            pv := pv and not grant;
        end if;
        fifo_wr <= wr;
        fifo_wdata <= wdata;

        -- 3. the events of the cycle: into their pending register, or dropped when it is full.
        -- An empty pending register takes its source's word whether or not there is an event
        -- (pend_valid qualifies it), so the load does not wait for the event logic.
        any_drop := false;
        drop_v := (others => '0');
        for s in 0 to N_SOURCES - 1 loop
            pend_load(s) <= not pv(s);
            if ev_valid(s) = '1' then
                if pv(s) = '1' then
                    -- a heartbeat meeting a full register carries no data: discarded uncounted
                    if s /= SRC_HEARTBEAT then
                        any_drop := true;
                        drop_v(s) := '1';
                    end if;
                else
                    pv(s) := '1';
                end if;
            end if;
        end loop;
        pend_valid_next <= pv;
        dropped <= drop_v;
        -- the first drop's timestamp is taken when no drop was unreported (first_drop)
        first_fresh_next <= '0' when unreported else '1';

        -- the count after this cycle's write; this cycle's drops are added in the next one
        if start = '1' or recorded then
            drops_acc_next <= (others => '0');
        else
            drops_acc_next <= drops;
        end if;
        drops_nz_next <= '1' when unreported or any_drop else '0';

        if any_drop then
            sticky_next <= '1';
        elsif start = '1' or clear_overflow = '1' then
            sticky_next <= '0';
        else
            sticky_next <= sticky;
        end if;
    end process;

    arbiter_state : process (clk, core_reset)
    begin
        if core_reset = '1' then
            pend_valid <= (others => '0');
            dropped_q <= (others => '0');
            group_cnt_q <= (others => (others => '0'));
            drops_acc <= (others => '0');
            drops_nz <= '0';
            record_hb_due <= '0';
            total_acc <= (others => '0');
            sticky <= '0';
        elsif rising_edge(clk) then
            pend_valid <= pend_valid_next;
            dropped_q <= dropped;
            group_cnt_q <= group_counts(dropped);
            drops_acc <= drops_acc_next;
            drops_nz <= drops_nz_next;
            record_hb_due <= due_next;
            if start = '1' then
                total_acc <= (others => '0');
            else
                total_acc <= total_dropped;
            end if;
            sticky <= sticky_next;
        end if;
    end process;

    -- pending words and the first drop's time are data, qualified by pend_valid and drops_nz
    arbiter_data : process (clk)
    begin
        if rising_edge(clk) then
            for s in SRC_HEARTBEAT to N_SOURCES - 1 loop
                if pend_load(s) = '1' then
                    pend_word(s) <= ev_word(s);
                end if;
            end loop;
            first_q <= first_drop;
            first_fresh_q <= first_fresh_next;
        end if;
    end process;

    word_fifo : entity work.orbitrig_word_fifo
        generic map (DEPTH => G_FIFO_DEPTH)
        port map (clk => clk, reset => core_reset, clear => start, wr_en => fifo_wr,
                  wr_data => fifo_wdata, rd_en => fifo_pop, head => fifo_head, level => fifo_occ,
                  empty => fifo_empty, full => fifo_full, almost_full => fifo_almost_full);

    ---------------------------------------------------------------------------------------------
    -- outputs
    ---------------------------------------------------------------------------------------------
    out_data <= fifo_head;
    out_valid <= head_valid;

    armed <= arm_q;
    overflow_sticky <= sticky;
    dropped_events <= std_logic_vector(total_dropped);
    timestamp <= x"0" & std_logic_vector(t_reg);
    fifo_level <= std_logic_vector(resize(fifo_occ, 32));
    firmware_id <= CORE_FIRMWARE_ID;
    firmware_version <= CORE_FIRMWARE_VERSION;
    clock_hz <= std_logic_vector(to_unsigned(G_CLOCK_HZ, 32));
    num_digital <= std_logic_vector(to_unsigned(G_N_DIGITAL, 8));
    num_analog <= std_logic_vector(to_unsigned(G_N_ANALOG, 8));
    fifo_depth <= std_logic_vector(to_unsigned(G_FIFO_DEPTH, 32));

end architecture;
