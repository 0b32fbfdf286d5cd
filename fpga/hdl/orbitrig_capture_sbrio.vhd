-- orbitrig capture core for the bench rig's NI sbRIO-9627, as one IP Integration Node.
--
-- A generic-free top level fixing the build configuration: 3 edge channels (the A outputs of
-- the three angle sensors), 2 analog channels (the proximity probes), a 1024-word output FIFO
-- and the 80 MHz capture clock; these are fpga.model.CoreConfig's defaults, so the host sees the
-- same NumDigital / NumAnalog / FifoDepth / ClockHz as with the emulator. To build another
-- configuration, copy this file and change the four constants below. Port meanings are those of
-- orbitrig_capture_core (fpga/SPEC.md section 8); docs/how-to/integrate-the-fpga-core.md shows
-- the wiring.

library ieee;
use ieee.std_logic_1164.all;

entity orbitrig_capture_sbrio is
    port (
        clk   : in std_logic;
        reset : in std_logic;

        din     : in std_logic_vector(2 downto 0);
        ai_data : in std_logic_vector(31 downto 0);

        out_data  : out std_logic_vector(63 downto 0);
        out_valid : out std_logic;
        out_ready : in  std_logic;

        arm                    : in std_logic;
        channel_enable         : in std_logic_vector(15 downto 0);
        edge_mode              : in std_logic_vector(31 downto 0);
        glitch_filter_ticks    : in std_logic_vector(15 downto 0);
        analog_enable          : in std_logic_vector(15 downto 0);
        analog_period_ticks    : in std_logic_vector(31 downto 0);
        heartbeat_period_ticks : in std_logic_vector(31 downto 0);
        timestamp_preload      : in std_logic_vector(63 downto 0);
        clear_overflow         : in std_logic;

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

architecture structure of orbitrig_capture_sbrio is
    constant BUILD_N_DIGITAL  : positive := 3;
    constant BUILD_N_ANALOG   : natural  := 2;
    constant BUILD_FIFO_DEPTH : positive := 1024;
    constant BUILD_CLOCK_HZ   : positive := 80_000_000;
begin
    core : entity work.orbitrig_capture_core
        generic map (
            G_N_DIGITAL => BUILD_N_DIGITAL, G_N_ANALOG => BUILD_N_ANALOG,
            G_FIFO_DEPTH => BUILD_FIFO_DEPTH, G_CLOCK_HZ => BUILD_CLOCK_HZ)
        port map (
            clk => clk, reset => reset, din => din, ai_data => ai_data,
            out_data => out_data, out_valid => out_valid, out_ready => out_ready,
            arm => arm, channel_enable => channel_enable, edge_mode => edge_mode,
            glitch_filter_ticks => glitch_filter_ticks, analog_enable => analog_enable,
            analog_period_ticks => analog_period_ticks,
            heartbeat_period_ticks => heartbeat_period_ticks,
            timestamp_preload => timestamp_preload, clear_overflow => clear_overflow,
            armed => armed, overflow_sticky => overflow_sticky, dropped_events => dropped_events,
            timestamp => timestamp, fifo_level => fifo_level, firmware_id => firmware_id,
            firmware_version => firmware_version, clock_hz => clock_hz,
            num_digital => num_digital, num_analog => num_analog, fifo_depth => fifo_depth);
end architecture;
