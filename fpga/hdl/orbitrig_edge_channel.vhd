-- One digital edge channel of the capture core: synchroniser, glitch filter with latched change
-- time, edge selection and the channel's sequence counter (fpga/SPEC.md section 4).
--
-- Cycle t is the work done at rising edge t. p(t) is what sync1 captures at edge t, so before
-- edge t sync1 holds p(t-1) and sync2 holds p(t-2) = y(t), the synchronised level of cycle t
-- (no logic reads sync1: a full two-flop synchroniser). level_d holds y(t-1). The filter
-- compares the two; an accepted edge is timestamped with the T of the cycle the pin changed
-- (t_prev2_40 = T(t-2) at the change of y), which compensates the latency of the synchroniser
-- and the filter exactly.
--
-- The stability counter is kept one step ahead: cnt_inc holds min(cnt + 1, 65535) for the
-- count of the previous cycle, so cnt(t) is either 1 (the level changed) or cnt_inc, and the
-- comparison with G reads a register, not the output of an incrementer.
--
-- The event of cycle t (ev_valid, ev_word) is combinational: the arbiter takes it into the
-- channel's pending register at the same edge.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

use work.orbitrig_capture_pkg.all;

entity orbitrig_edge_channel is
    generic (
        CHANNEL : natural range 0 to 15 := 0
    );
    port (
        clk           : in  std_logic;
        reset         : in  std_logic;  -- asynchronous, active high
        din           : in  std_logic;  -- the pin, asynchronous to clk
        start         : in  std_logic;  -- cycle 0: the first edge sampling arm = 1
        armed         : in  std_logic;  -- arm = 1 in this cycle: events may be generated
        glitch_ticks  : in  std_logic_vector(15 downto 0);  -- G (0 acts as 1)
        enable        : in  std_logic;  -- ChannelEnable bit of this channel
        rise_enable   : in  std_logic;  -- EdgeMode bit 2k
        fall_enable   : in  std_logic;  -- EdgeMode bit 2k+1
        t_prev2_40    : in  std_logic_vector(EVENT_TS_BITS - 1 downto 0);  -- T(t-2) mod 2^40
        ev_valid      : out std_logic;
        ev_word       : out word_t;
        ev_t40_q      : out std_logic_vector(EVENT_TS_BITS - 1 downto 0)  -- t40 of ev_word, a cycle later
    );
end entity;

architecture rtl of orbitrig_edge_channel is

    constant CNT_MAX : unsigned(15 downto 0) := (others => '1');

    signal sync1, sync2 : std_logic := '0';
    signal level_d      : std_logic := '0';               -- y(t-1)
    signal level_f      : std_logic := '0';               -- accepted level F
    signal cnt_inc      : unsigned(15 downto 0) := CNT_MAX;  -- min(cnt(t-1) + 1, 65535)
    signal change_t40   : std_logic_vector(EVENT_TS_BITS - 1 downto 0) := (others => '0');
    signal seq          : unsigned(14 downto 0) := (others => '0');

    signal changed      : std_logic;  -- y(t) /= y(t-1): cnt(t) = 1
    signal stable_g     : std_logic;  -- cnt(t) >= G
    signal tc_next      : std_logic_vector(EVENT_TS_BITS - 1 downto 0);
    signal accept       : std_logic;
    signal selected     : std_logic;
    signal event_now    : std_logic;

    attribute ASYNC_REG : string;
    attribute ASYNC_REG of sync1 : signal is "TRUE";
    attribute ASYNC_REG of sync2 : signal is "TRUE";

begin

    -- y(t) = sync2, y(t-1) = level_d
    changed <= sync2 xor level_d;
    tc_next <= t_prev2_40 when sync2 /= level_d else change_t40;

    -- cnt(t) >= 1 always, so comparing with G directly also makes G = 0 act as 1
    stable_g <= '1' when unsigned(glitch_ticks) <= 1 else '0' when changed = '1' else
                '1' when cnt_inc >= unsigned(glitch_ticks) else '0';
    accept <= '1' when sync2 /= level_f and stable_g = '1' else '0';
    selected <= enable and rise_enable when sync2 = '1' else enable and fall_enable;
    event_now <= accept and selected and armed and not start;

    ev_valid <= event_now;
    ev_word <= edge_word(CHANNEL, sync2, seq, tc_next);
    ev_t40_q <= change_t40;

    synchroniser : process (clk, reset)
    begin
        if reset = '1' then
            sync1 <= '0';
            sync2 <= '0';
            level_d <= '0';
        elsif rising_edge(clk) then
            sync1 <= din;
            sync2 <= sync1;
            level_d <= sync2;
        end if;
    end process;

    filter : process (clk, reset)
    begin
        if reset = '1' then
            level_f <= '0';
            cnt_inc <= CNT_MAX;
            seq <= (others => '0');
        elsif rising_edge(clk) then
            if start = '1' then
                -- arming: the level the pin already has is not an edge (cnt = 65535)
                level_f <= sync2;
                cnt_inc <= CNT_MAX;
                seq <= (others => '0');
            else
                -- min(cnt(t) + 1, 65535): 2 after a change, else one step further
                if changed = '1' then
                    cnt_inc <= to_unsigned(2, 16);
                elsif cnt_inc /= CNT_MAX then
                    cnt_inc <= cnt_inc + 1;
                end if;
                if accept = '1' then
                    level_f <= sync2;
                end if;
                if event_now = '1' then
                    seq <= seq + 1;
                end if;
            end if;
        end if;
    end process;

    -- the change time is data: no reset needed (it is loaded before any edge can use it)
    change_time : process (clk)
    begin
        if rising_edge(clk) then
            change_t40 <= tc_next;
        end if;
    end process;

end architecture;
